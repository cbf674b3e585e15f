# Next-pose predictor over motion snippets (training/train.py next_pose).
# The MLP sees a snippet (s = 7 kept poses x 28 joints x 3, pelvis frame of the newest pose)
# and predicts the next kept pose's 28 joints in that frame; loss = mean joint distance (m).
hidden: [256, 256]
dropout: 0.1
learning_rate: 1.0e-3
weight_decay: 1.0e-4
batch_size: 64
epochs: 60
seed: 0
