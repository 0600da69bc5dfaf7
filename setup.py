"""Maps the top-level folders into the vtbench namespace.

``tasks/`` and ``baselines/`` would collide with existing PyPI packages if installed under their bare
names, so they ship as ``vtbench.tasks`` and ``vtbench.baselines``; ``assets/`` ships as package data.
Sub-packages are discovered, so adding a task or agent folder needs no edit here.
"""

from setuptools import find_packages, setup

ROOTS = {
    "vtbench": "vtbench",
    "vtbench.tasks": "tasks",
    "vtbench.baselines": "baselines",
    "vtbench.omnivta": "omnivta",
    "vtbench.assets": "assets",
}

packages, package_dir = [], {}
for name, folder in ROOTS.items():
    package_dir[name] = folder
    packages.append(name)
    for sub in find_packages(folder):
        packages.append(f"{name}.{sub}")
        package_dir[f"{name}.{sub}"] = f"{folder}/{sub.replace('.', '/')}"

setup(
    packages=packages,
    package_dir=package_dir,
    package_data={
        "vtbench.assets": ["**/*"],
        "vtbench.tasks": ["**/*.md"],
        "vtbench.baselines": ["**/*.md", "**/checkpoints/*"],
        "vtbench.omnivta": ["**/*.md", "**/checkpoints/*"],
        "vtbench": ["py.typed", "data/recipes/*.json"],
    },
    include_package_data=True,
)
