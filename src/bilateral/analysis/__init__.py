"""What is computed from a Scenario or a run: the stability certificate (Theorem 1, the sampled
loop), the Lyapunov-Krasovskii functional, metrics, the summary and the paper's claims."""
