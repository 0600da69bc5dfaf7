"""rdp: Reactive Diffusion Policy (Xue et al., RSS 2025), the paper's slow-fast baseline.

:mod:`.modeling` holds its asymmetric tokenizer (a latent code of an action chunk, decoded at the
control rate with that step's touch) and :class:`.modeling.RDPPolicy`, the tokenizer joined to a
latent diffusion policy and trained in two stages. The agent around it (training command,
checkpoints, the 15 Hz plan and the 60 Hz decoding step) is not assembled yet, so ``rdp`` stays
reserved in ``vtbench list agents``.
"""
