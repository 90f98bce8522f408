"""``gammaln`` without SciPy, for the reference implementation (math.lgamma, vectorised)."""

import math

import numpy as np

gammaln = np.vectorize(math.lgamma, otypes=[float])
