# Sequence activity classifier over motion snippets (training/train.py activity): the MLP
# sees a frame's snippet and gives class logits; loss = cross entropy.
hidden: [256, 256]
dropout: 0.2
learning_rate: 1.0e-3
weight_decay: 1.0e-4
batch_size: 64
epochs: 40
seed: 0
