# Software of every rule (used with `snakemake --use-conda`): the runtime part of environment.yml,
# same floors and ceilings. The rule scripts import the surfmnet package from this repository checkout.
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python=3.11
  - numpy>=1.24,<3
  - scipy>=1.10,<2
  - "pytorch >=2.1,<3 cpu*"
  - trimesh>=4.0,<6
  - h5py>=3.8,<4
  - matplotlib-base>=3.7,<4
  - tqdm>=4.60,<5
  - pyyaml>=6.0,<7
  - threadpoolctl>=3.1,<4
  - pip
  - pip:
      - pymeshlab>=2023.12
      - potpourri3d>=1.0,<2
      - tvb-gdist>=2.9.2,<3
      - robust-laplacian>=0.2.7,<2
