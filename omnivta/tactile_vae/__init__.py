"""OmniVTA's TactileVAE: causal spatio-temporal tactile latents with an implicit decoder."""

from vtbench.omnivta.tactile_vae.configuration import TactileVAEConfig
from vtbench.omnivta.tactile_vae.modeling import TactileVAE

__all__ = ["TactileVAE", "TactileVAEConfig"]
