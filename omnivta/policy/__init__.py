"""OmniVTA's adaptive fusion policy (AFP): the LTD encoder, the contact-gated fusion of touch
and vision and the policy around them (:mod:`.modeling`: :class:`.modeling.AFPPolicy`, the core's
diffusion head on the fused condition, trained with the action loss and 0.2 x the contact BCE),
its settings (:mod:`.configuration`). Not assembled yet: the windows' TactileVAE latents and world
model predictions (the batch keys of :mod:`.modeling`), the agents ``omnivta`` and
``omnivta_no_rltc``, which stay reserved."""
