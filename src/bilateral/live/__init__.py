"""Live operation: sides, drivers, packets, the peer link, the handshake, nodes, the network
emulator, the in-process pair and replay."""
