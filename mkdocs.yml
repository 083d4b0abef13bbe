# The documentation site: `make docs` builds it into site/ (mkdocs build --strict).
site_name: fpca-motion-pipeline
site_description: Human arm movements -> functional principal components -> human-like motion planning (Averta et al.)
docs_dir: docs
site_dir: site
exclude_docs: |
  griffe_rst.py
strict: true                 # every warning (a broken link, a missing anchor, a docstring mkdocstrings cannot read) fails the build

validation:                  # what counts as a warning
  nav:
    omitted_files: warn      # a page in docs/ that the nav does not list
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn          # a link to a page or file that does not exist
    anchors: warn            # a link to a heading that does not exist
    absolute_links: warn
    unrecognized_links: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:       # docs/benchmarks.md includes benchmarks/README.md
      base_path: [.]
      check_paths: true
  - pymdownx.arithmatex:     # $...$ and $$...$$ kept for MathJax, loaded by the reader's browser
      generic: true

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - autorefs
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            extensions: [docs/griffe_rst.py]   # the docstrings' reStructuredText roles, maths and tables as Markdown
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_submodules: true
            members_order: source
            heading_level: 2
            merge_init_into_class: true
            show_signature_annotations: false
            filters: ["!^_"]

nav:
  - Home: index.md
  - Using it:
      - Configuration: configuration.md
      - Runs, outputs and the cache: runs-and-cache.md
      - Experiment tracking: tracking.md
      - Rerun recordings: recordings.md
      - Recorded data: recorded-data.md
      - The UE-ADL database: ue-adl.md
  - The method:
      - method/index.md
      - The arm and its markers: method/arm.md
      - synth: method/synth.md
      - calibrate (eq. 1-2): method/calibrate.md
      - identify (eq. 3): method/identify.md
      - normalize (eq. 4): method/normalize.md
      - fpca (eq. 5-8): method/fpca.md
      - plan (eq. 10-19, Algorithm 1): method/plan.md
      - evaluate: method/evaluate.md
  - Architecture: architecture.md
  - Benchmarks: benchmarks.md
  - API reference:
      - reference/index.md
      - pipeline.config: reference/config.md
      - pipeline.runner and stages: reference/runner.md
      - core.vocabulary: reference/core-vocabulary.md
      - core.arm: reference/core-arm.md
      - core.markers: reference/core-markers.md
      - core.motion: reference/core-motion.md
      - core.io: reference/core-io.md
      - core.artifacts: reference/core-artifacts.md
      - core.runs: reference/core-runs.md
      - core.subjects: reference/core-subjects.md
      - stages.synth: reference/stage-synth.md
      - stages.calibrate: reference/stage-calibrate.md
      - stages.identify: reference/stage-identify.md
      - stages.normalize: reference/stage-normalize.md
      - stages.fpca: reference/stage-fpca.md
      - stages.plan: reference/stage-plan.md
      - stages.evaluate: reference/stage-evaluate.md
      - Tools (runs, recorded_check): reference/tools.md
