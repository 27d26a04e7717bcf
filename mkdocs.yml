# Optional: `pip install mkdocs && mkdocs serve` renders docs/ as a site (mkdocs is not in requirements.lock).
site_name: focops-jax
docs_dir: docs
nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Reproducing the paper: reproducing.md
  - "FOCOPS: equations to code": focops.md
  - Baselines: baselines.md
  - Tasks: envs.md
  - Cost semantics: cost-semantics.md
  - "Outputs: what each number is called": outputs.md
  - Reliability: reliability.md
  - Several hosts: multihost.md
markdown_extensions:
  - tables
