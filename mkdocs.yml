site_name: jedp
site_description: JEDP-RL for tendon-driven deformable endoscopes, in MuJoCo
docs_dir: docs
site_dir: site
strict: true
nav:
  - Home: index.md
  - Anatomies: anatomies.md
  - Environments: environments.md
  - Method and baselines: method.md
  - Evaluation and the study: study.md
  - Results: results.md
  - Ray clusters: ray.md
  - Benchmarks: benchmarks.md
  - Reliability: reliability.md
  - Package layout: layout.md
  - API: api.md
  - Study folders:
      - 5-seed v1 study: study_v1/README.md
      - 5-seed v1 report: study_v1/report.md
      - 1-seed v1 report: quick_report_v1/report.md
      - 1-seed v2 report (the main job): quick_report_v2/report.md
      - v0 report: quick_report_v0/report.md
      - v0 async quick study: quick_v0_async/README.md
# The study folders' data (run folders, evaluations, state) are not pages; their reports and figures are.
exclude_docs: |
  runs/
  evals/
  controllers/
  *.json
  *.html
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            show_source: false
            docstring_style: sphinx
            show_root_heading: true
            heading_level: 2
validation:
  links:
    not_found: warn
    anchors: warn
