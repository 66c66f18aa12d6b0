# Conda route (alternative to `make test` / `make demo`, which use a stdlib venv + pip):
#   conda env create -f environment.yml && conda activate prosody-head-gesture
# Keep in step with pyproject.toml: tests/test_environment.py checks that both name the
# same dependencies with the same version bounds.
name: prosody-head-gesture
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python=3.11
  - pip
  # runtime ([project] dependencies)
  - numpy >=1.24
  - scipy >=1.10
  - numba >=0.58
  - pomegranate >=1.0,<2
  - pytorch-cpu            # CPU-only torch, needed by pomegranate (pip pins it in constraints.txt)
  - praat-parselmouth >=0.4.3
  - matplotlib >=3.7
  - pyvista >=0.42
  - papermill >=2.5
  - ipykernel >=6.25
  - pyyaml >=6.0
  - tqdm >=4.65
  - threadpoolctl >=3.1
  - scikit-learn >=1.3
  - imageio-ffmpeg >=0.4.9
  - jupyterlab >=4.0
  - ipywidgets >=8.0
  - trame >=3.5
  - trame-vtk >=2.8
  - trame-vuetify >=2.4
  - trame-pyvista >=0.3.6
  - anywidget >=0.9
  - dask >=2024.1
  - distributed >=2024.1
  # tests ([project.optional-dependencies] test)
  - pytest >=7.4
  - hmmlearn >=0.3.2
  - selenium >=4.15
  - import-linter >=2.1
  - pip:
      # not on conda-forge under this name (conda-forge's opencv is a different build)
      - opencv-contrib-python-headless>=4.8
      - -e .
