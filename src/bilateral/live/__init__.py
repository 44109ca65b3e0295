"""Live operation: the packets two nodes exchange and the network emulator between them."""
