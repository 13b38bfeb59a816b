"""Force laws: one file per family, each a parameter set, its cutoff and its kernels."""
