# conda env create -f environment.yml && conda activate surfmnet
# The same packages, floors and ceilings as pyproject.toml. pytorch is conda-forge's CPU build
# (`*=cpu*`); for a CUDA GPU use `pytorch=*=cuda*` instead. snakemake and its SLURM executor plugin
# come from bioconda, everything else from conda-forge; packages that conda-forge does not carry
# reliably come from PyPI.
name: surfmnet
channels:
  - conda-forge
  - bioconda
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
  - jsonschema>=4.0,<5
  - snakemake>=8.0,<10
  - snakemake-executor-plugin-slurm>=0.10,<3
  - pytest>=7,<10
  - ruff=0.17.7
  - snakefmt=2.1.0
  - pip
  - pip:
      - pymeshlab>=2023.12
      - potpourri3d>=1.0,<2
      - tvb-gdist>=2.9.2,<3
      - robust-laplacian>=0.2.7,<2
      - pyfmaps>=1.0,<2
      - -e .
