# Conda environment with the same pins as requirements.lock (pip installs them).
#   conda env create -f environment.yml && conda activate eits
#   python -m ipykernel install --sys-prefix --name eits
name: eits
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -r requirements.lock
      - -e .
