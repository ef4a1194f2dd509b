# The docs site: `pip install '.[docs]'` then `mkdocs build --strict` (CI) or `mkdocs serve`.
# strict turns every warning below into a failure, so a link to a missing page or anchor
# breaks the build.
site_name: qpbench
site_description: A QP-solver benchmark for model predictive control (drone-racing LMPC)
docs_dir: docs
site_dir: site
theme:
  name: mkdocs
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Reproducing the paper: paper.md
  - Commands and runs: commands.md
  - Backends and forms: backends.md
  - Constraint forms and judging rules: constraints.md
  - The report: report.md
  - Results format: results-format.md
  - Tradeoff: tradeoff.md
  - Budget: budget.md
  - Sweeps and clusters: sweeps.md
  - Beyond the paper: beyond.md
  - CI: ci.md
  - Benchmark scripts: benchmarks.md
  - Architecture: architecture.md
  - Measurements: measurements.md
