"""Physical and numerical constants shared by every layer (SI units)."""
import math

TWO_PI = 2.0 * math.pi
P_REF = 20e-6  # Pa, 0 dB SPL (RMS)
