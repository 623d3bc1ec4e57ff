"""The packages of the wheel: `tripteron_rps` and its subpackages, the harness `validate`, and
`models/` as
`tripteron_rps.models` (the parameter files, xacro trees, mechanism folders and generated
models; pyproject.toml ships every file in it as package data). The rest of the metadata is in
pyproject.toml.
"""

from setuptools import find_packages, setup

setup(
    packages=[*find_packages(include=["tripteron_rps", "tripteron_rps.*", "validate",
                                      "validate.*"]), "tripteron_rps.models"],
    package_dir={"tripteron_rps.models": "models"},
)
