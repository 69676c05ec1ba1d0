# Conda environment for `snakemake --use-conda`: Python 3.11 and this package (CPU torch pinned).
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - torch==2.13.0
      - -e ../..
