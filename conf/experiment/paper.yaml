# @package _global_
# The paper's training: 10 000 missions, evaluation every 200 on 50 held-out missions: the
# defaults of ExperimentConfig (lgpmarl/config.py).
{}
