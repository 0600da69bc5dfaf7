"""The learning core: the networks, diffusion, normalisation and optimisation learned agents share.

Agents (``vtbench.baselines.*``, ``vtbench.omnivta``) and trainers compose these pieces; nothing
here knows a task or an agent. Modules (see ``vtbench/learning/README.md`` for sizes and costs):

* ``config``: the frozen dataclass configs and their dict round trip for checkpoints;
* ``encoders``: ResNet-style image encoder with spatial softmax, PCA and conv tactile encoders,
  proprio MLP;
* ``unet``: Diffusion Policy's conditional 1-D U-Net with FiLM;
* ``diffusion``: squared-cosine DDPM training loss and DDIM sampling;
* ``normalize``: min-max normalisation to [-1, 1] (constant dimensions included);
* ``augment``: random / centre crops;
* ``ema``: the EMA of weights; ``optim``: AdamW with warm-up and cosine decay;
* ``bench``: parameters and one-thread CPU costs of the default sizes.

Model checkpoints are ``vtbench.agents.checkpoint.save_model_checkpoint`` files.
"""
