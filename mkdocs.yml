site_name: grimgep
site_description: Robust goal exploration in visual deep reinforcement learning (GRIMGEP)
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks/
  **/runs/
not_in_nav: |
  **/table.md
  **/statements.md
  **/chain.md
  **/buffer_rooms.md
  horizon/refit_probe.md
  horizon/history_window.md
  horizon/cluster_study.md
  probe/landscape/pixels.md
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - search.suggest
    - content.code.copy
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
hooks:
  - docs/hooks/site_hooks.py
extra:
  # the offline plugin's Web Worker shim for search on file://, from docs/ rather than a CDN, so
  # that search works with no network too (the plugin adds its CDN one only where none named
  # iframe-worker is listed here)
  polyfills:
    - javascripts/iframe-worker-1.0.4-shim.js
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  # search from site/index.html opened as a file, no server: the index inlined into
  # search/search_index.js, and page URLs as files (reference/api.html, not reference/api/),
  # since this plugin turns use_directory_urls off
  - offline
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 2
            show_attribute_values: false
  # docs/tutorial.ipynb as a page (nbconvert renders it as it is committed: without outputs).
  # execute false: tests/test_tutorial.py runs it; include only notebooks, since the plugin's
  # default also turns docs/**/*.py into pages; cache false: no .cache/ in the checkout;
  # ignore_h1_titles: the nav's title, not the notebook's first heading
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false
      cache: false
      ignore_h1_titles: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorial (notebook): tutorial.ipynb
  - What the agent does: agent.md
  - Concepts:
      - Algorithm 2, line by line: concepts.md
      - GRIMGEP: grimgep.md
      - Training an agent: training.md
  - Environments: environments.md
  - Extending:
      - Your own goal sampler: extending/sampler.md
      - Your own environment: extending/environment.md
      - Your own embedder: extending/embedder.md
  - Reference:
      - Command line: reference/cli.md
      - Python API: reference/api.md
  - Experiments and results:
      - Overview: experiments.md
      - repro-2d: repro-2d/README.md
      - repro-3d: repro-3d/README.md
      - ALP and its noise: alp-noise/README.md
      - Learnability probe: probe/README.md
      - perf-3d: perf-3d/README.md
      - perf-2d: perf-2d/README.md
      - The paper's horizon: horizon/README.md
      - "horizon: the pilot": horizon/pilot.md
      - "horizon: clusters and rooms": horizon/clusters.md
      - "horizon: the novelty-fit pilot": horizon/novelty-pilot.md
      - fp32 vs bf16: precision/README.md
  - Benchmarks:
      - Overview: benchmarks/README.md
      - SAC updates and the learning check: benchmarks/sac.md
      - Environment steps and rendering: benchmarks/environments.md
      - The pretrained embedder: benchmarks/embedder.md
      - GRIMGEP's share of an epoch: benchmarks/grimgep-cost.md
      - Epoch times by config and sampler: benchmarks/epochs.md
      - An epoch at the paper's horizon: benchmarks/horizon-phases.md
      - GRIM-CountBased at epoch 750: benchmarks/horizon-resumed.md
      - "Long runs: memory and a full disk": benchmarks/long-runs.md
  - Differences from the paper: differences.md
  - Architecture: architecture.md
  - Development: development.md
