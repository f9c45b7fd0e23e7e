site_name: herding
site_description: >-
  Force models of collective motion (forcefit), the Strömbom shepherding simulator (dogsim),
  and the studies that reproduce C. K. Go's thesis on shepherding and horse herding.
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _griffe/
  _tools/
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: light mode

nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Concepts: concepts.md
  - Tutorials:
      - Quickstart: tutorials/quickstart.md
      - Fit your own herd from a CSV: tutorials/your_data.md
      - Add a species' term (zebrafish): tutorials/new_species.md
      - Shepherding with dogsim: tutorials/shepherding.md
      - Train and evaluate a dog: tutorials/behavioural_cloning.md
      - Model selection: tutorials/model_selection.md
      - Run a sweep on a dask cluster: tutorials/dask.md
  - Studies:
      - studies/index.md
      - heuristic: studies/heuristic.md
      - sheep_recovery: studies/sheep_recovery.md
      - harem: studies/harem.md
      - model_selection: studies/model_selection.md
      - ablation: studies/ablation.md
      - time_varying: studies/time_varying.md
      - herder: studies/herder.md
      - nonlinear: studies/nonlinear.md
      - fish: studies/fish.md
      - kernels: studies/kernels.md
      - bc_learning_curve: studies/bc_learning_curve.md
      - bc_generalisation: studies/bc_generalisation.md
      - bc_curriculum: studies/bc_curriculum.md
      - large_flocks: studies/large_flocks.md
      - performance: studies/performance.md
  - API reference:
      - forcefit:
          - api/forcefit/index.md
          - forcefit.data: api/forcefit/data.md
          - forcefit.preprocess: api/forcefit/preprocess.md
          - forcefit.geometry: api/forcefit/geometry.md
          - forcefit.terms: api/forcefit/terms.md
          - forcefit.herding: api/forcefit/herding.md
          - forcefit.arena: api/forcefit/arena.md
          - forcefit.neighbours: api/forcefit/neighbours.md
          - forcefit.library: api/forcefit/library.md
          - forcefit.kernels: api/forcefit/kernels.md
          - forcefit.regressors: api/forcefit/regressors.md
          - forcefit.model: api/forcefit/model.md
          - forcefit.metrics: api/forcefit/metrics.md
          - forcefit.selection: api/forcefit/selection.md
          - forcefit.splitters: api/forcefit/splitters.md
          - forcefit.search: api/forcefit/search.md
          - forcefit.delays: api/forcefit/delays.md
          - forcefit.forecast: api/forcefit/forecast.md
          - forcefit.nonlinear: api/forcefit/nonlinear.md
          - forcefit.synthetic: api/forcefit/synthetic.md
          - forcefit.datasets: api/forcefit/datasets.md
          - forcefit.cli: api/forcefit/cli.md
          - forcefit.validation: api/forcefit/validation.md
      - dogsim:
          - api/dogsim/index.md
          - dogsim.flock: api/dogsim/flock.md
          - dogsim.shepherd: api/dogsim/shepherd.md
          - dogsim.fused: api/dogsim/fused.md
          - dogsim.env: api/dogsim/env.md
          - dogsim.vector: api/dogsim/vector.md
          - dogsim.parallel: api/dogsim/parallel.md
          - dogsim.runner: api/dogsim/runner.md
          - dogsim.evaluate: api/dogsim/evaluate.md
          - dogsim.render: api/dogsim/render.md
          - dogsim.demos: api/dogsim/demos.md
          - dogsim.encodings: api/dogsim/encodings.md
          - dogsim.bc: api/dogsim/bc.md
          - dogsim.policies: api/dogsim/policies.md
          - dogsim.datasets: api/dogsim/datasets.md
          - dogsim.fitted: api/dogsim/fitted.md
          - dogsim.cli: api/dogsim/cli.md
      - studies: api/studies.md

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite
  - pymdownx.arithmatex:
      generic: true

extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            docstring_section_style: table
            filters: public
            members_order: source
            show_root_heading: true
            show_root_full_path: true
            heading_level: 1
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            merge_init_into_class: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_if_no_docstring: true
            extensions:
              - docs/_griffe/rst_markup.py
