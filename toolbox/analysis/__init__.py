"""Analysis of a linear model or of measured data: modal analysis and
participation factors, mode tracking, DMD (batch and streaming), SVD rank
selection, system identification (ERA) and the paper's objective J(K)."""
