# Double Dueling DQN with prioritised replay: the paper's learning parameters, which are the
# defaults of AlgoConfig in lgpmarl/config.py (override any key: algo.lr=5e-4).
{}
