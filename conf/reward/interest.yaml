# Reward the drop of sigma^2 over the cells of interest (mu + beta sigma >= threshold): the RHP's
# acquisition as a reward (docs/method.md, "Rewards"); reward.beta and reward.threshold as rhp's.
kind: interest
