"""lgpmarl: batched multi-agent informative path planning with local Gaussian processes."""
