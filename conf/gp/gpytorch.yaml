# The same local GPs fitted and predicted with GPyTorch exact inference (BatchExactGP), ~10x slower.
backend: gpytorch
