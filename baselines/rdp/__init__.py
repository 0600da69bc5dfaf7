"""rdp: Reactive Diffusion Policy (Xue et al., RSS 2025), the paper's slow-fast baseline.

:mod:`.modeling` holds its asymmetric tokenizer (a latent code of an action chunk, decoded at the
control rate with that step's touch). The agent (a latent diffusion policy over the codes at
15 Hz, the decoder at 60 Hz) is not assembled yet, so ``rdp`` stays reserved in
``vtbench list agents``.
"""
