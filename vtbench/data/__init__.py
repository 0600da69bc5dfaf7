"""vtbench.data: the demonstration-dataset layer.

| module | what |
| --- | --- |
| ``episode_file`` | the native multi-rate episode file format (HDF5, one file per episode, atomic writes): write, read |
| ``recorder`` | ``EpisodeRecorder``: an episode from a live env, every stream at its own rate |
| ``store`` | the dataset folder: episode files, the index, ``dataset.json`` |
| ``verify`` | ``verify_dataset``: structure, rates and checksums of every episode file |
| ``collect`` | expert collection: slots, seeds (disjoint from evaluation seeds), perturbed recovery episodes, workers, resume |
| ``labels`` | tactile valid bands per task and the ``out_of_band`` / ``recovery`` label streams (RLTC data) |
| ``replay`` | anchored re-simulation from the stored states: re-render with another sensor / camera, ``--check`` |
| ``torch_dataset`` | ``WindowDataset``: the paper's training windows (2 visual, 8 tactile, 2 proprio, 6 actions) + normalisation |
| ``export`` | Minari and LeRobotDataset v3 exports |
| ``stats`` | per-family statistics, figure and CSV (contact ratio, area / force deciles, PCA embedding) |
| ``cli`` | ``vtbench collect`` and ``vtbench data verify|index|label|replay|export|stats`` |

Usage::

    vtbench collect --task wipe --objects train --episodes 150 --out data/wipe --workers 2 \\
        --embodiment both --recovery-fraction 0.2
    vtbench data verify data/wipe
    vtbench data replay data/wipe --check
    vtbench data replay data/wipe --sensor gelsight_mini --image-size 128 --out data/wipe_gs
    vtbench data export data/wipe --format lerobot --out data/wipe_lerobot
    vtbench data stats data/ --out data/stats

Submodules import h5py / torch / minari / pyarrow; this package itself imports nothing heavy.
"""
