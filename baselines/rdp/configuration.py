"""RDP's configuration: DP+tactile's slow policy predicting latent codes, and the tokenizer.

The slow policy sees DP+tactile's window (2 wrist frames, both pads' PCA features of 8 tactile
frames through the 32-wide bottleneck, 2 proprio samples) with DP's encoders and U-Net, and
predicts the 6 codes of a 24-step control-rate chunk (0.4 s, DP's 6 actions at 15 Hz). The
tokenizer follows RDP's public configuration: a two-layer Conv1d encoder (one code per 4 control
steps), latent 8, KL weight 1e-6, a GRU decoder of hidden size 32 reading, each control step,
that step's 2 x 15 PCA features of the two pads (the slow policy's own PCA bases).

Training runs in two stages into one ``--out``: the tokenizer (``OUT/tokenizer``, 3,000 steps at
lr 1e-3: a 12k-parameter model whose steps cost the data loading only) and then the latent policy
(``OUT``, DP's 6,000 steps). ``--set tokenizer_train.<field>=...`` addresses the first stage,
``--set train.<field>=...`` the second.
"""

import dataclasses

from vtbench.baselines.dp_tactile.configuration import INFERENCE_STEPS as DPT_INFERENCE_STEPS
from vtbench.baselines.dp_tactile.configuration import POLICY as DPT_POLICY
from vtbench.baselines.dp_tactile.configuration import TRAIN as DPT_TRAIN
from vtbench.baselines.rdp.modeling import RDPConfig, TokenizerConfig

from vtbench.learning.config import OptimConfig

POLICY = RDPConfig(policy=DPT_POLICY, tokenizer=TokenizerConfig(), control_chunk=24)
TOKENIZER_TRAIN = dataclasses.replace(
    DPT_TRAIN,
    steps=3000,
    eval_every=500,
    optim=OptimConfig(lr=1e-3, warmup_steps=100, total_steps=3000),
)
TRAIN = DPT_TRAIN
INFERENCE_STEPS = DPT_INFERENCE_STEPS
