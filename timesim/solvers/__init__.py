"""Solvers of a designed model: state space, eigenmodes, poles, frequency domain,
quadrature and spectral self-tuning."""
