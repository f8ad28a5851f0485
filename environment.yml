# conda users: conda env create -f environment.yml && conda activate laiflow && pip install -e . --no-deps
# Keep in step with pyproject.toml (tests/test_packaging.py checks it).
name: laiflow
channels:
  - conda-forge
dependencies:
  - python>=3.11
  - pip
  - numpy>=1.26
  - scipy>=1.11
  - numba>=0.60
  - pyvista>=0.43
  - pydantic>=2.5
  - pyyaml>=6
  - laspy>=2.5
  - lazrs-python
  - papermill>=2.5
  - nbconvert>=7
  - ipykernel>=6
  - jupyterlab>=4
  - matplotlib>=3.8
  - dask>=2024.1
  - distributed>=2024.1
  - trimesh>=4.0
  - tqdm>=4.66
  - pytest>=8
  - pytest-xdist>=3
  - hypothesis>=6
  - minisom>=2.3
  - mypy>=1.8
  - ruff>=0.17  # tests/test_lint.py: the tree is clean under this version's format style and rules
  - wheel
  - pip:
      - open3d-cpu>=0.18
