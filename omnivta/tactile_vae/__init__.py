"""OmniVTA's TactileVAE: causal spatio-temporal tactile latents with an implicit decoder.

Two learned components (:mod:`vtbench.learning.components`): ``tactile_vae`` and the
reconstruction table's ``tactile_pointnet`` baseline; ``vtbench train --component NAME``,
``vtbench components table tactile_vae``.
"""

from vtbench.omnivta.tactile_vae.configuration import TactileVAEConfig
from vtbench.omnivta.tactile_vae.modeling import TactileVAE
from vtbench.omnivta.tactile_vae.training import CHECKPOINT_DIR, component_trainer, load_model

from vtbench.learning.components import Component


def _load(path):
    return load_model(path)[0]


def _table(directory="leaderboard/components"):
    from vtbench.omnivta.tactile_vae.table import reconstruction_table, write_table

    vae, pointnet = (CHECKPOINT_DIR / f"{n}.pt" for n in ("tactile_vae", "tactile_pointnet"))
    return write_table(
        reconstruction_table(vae, pointnet if pointnet.exists() else None), directory
    )


COMPONENT = {
    "tactile_vae": Component(
        "tactile_vae",
        "TactileVAE: causal 3-D conv encoder of marker fields, implicit decoder (all sensors)",
        component_trainer("tactile_vae"),
        _load,
        CHECKPOINT_DIR / "tactile_vae.pt",
        _table,
    ),
    "tactile_pointnet": Component(
        "tactile_pointnet",
        "PointNet autoencoder of marker fields (the TactileVAE table's baseline)",
        component_trainer("tactile_pointnet"),
        _load,
        CHECKPOINT_DIR / "tactile_pointnet.pt",
    ),
}

__all__ = ["COMPONENT", "TactileVAE", "TactileVAEConfig"]
