# The same local GPs fitted and predicted with GPyTorch exact inference (BatchExactGP), ~10x slower:
# the grid start, then GPyTorch's Adam (the only optimiser of this backend).
backend: gpytorch
optimizer: adam
