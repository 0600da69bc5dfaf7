"""OmniVTA's adaptive fusion policy (AFP): the LTD encoder and the contact-gated fusion of touch
and vision (:mod:`.modeling`), its settings (:mod:`.configuration`). The agents built on it
(``omnivta``, ``omnivta_no_rltc``) are not assembled yet, so both names stay reserved."""
