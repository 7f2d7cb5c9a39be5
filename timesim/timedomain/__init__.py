"""The time domain: the stepper and its kernels, inputs, online adaptation, and the
checkpointed run (plan, loop, statistics, progress, run API)."""
