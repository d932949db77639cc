# The documentation site: `make docs` builds it strictly into site/ (CI runs it after the tests).
site_name: introspect
site_description: "Robot introspection: internal states learned from a controller's own neuron activations"
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false  # the built site also browses from disk (file://)

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

extra_css:
  - stylesheets/extra.css

# Build-time hooks (not pages): the CLI reference, rendered from the command line's own parsers; links
# to repository files outside docs/ (they work on the repository) written as the files' paths; the
# docstrings' Sphinx roles (:func:`x`) written as plain code; every page checked for rendering faults.
hooks:
  - docs/hooks/cli_reference.py
  - docs/hooks/repo_links.py
  - docs/hooks/docstring_roles.py
  - docs/hooks/rendering.py
exclude_docs: |
  hooks/
not_in_nav: |
  /baseline/fe-draws/README.md
  /baseline/lineage-draws/README.md
  /sb3-example/results.md
  /monitor/tables.md
  /monitor/tables-noise.md
  /sb3-monitor/table.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path:
        - !relative $config_dir
      check_paths: true

plugins:
  - search
  - offline  # Material's: the search index ships as a script, so search works from disk (file://) too
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false  # the types are the signature's annotations
            docstring_section_style: list
            members_order: source
            filters: ["!^_"]
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            heading_level: 2

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Troubleshooting: troubleshooting.md
  - How-to:
      - Add a paper claim: howto/add-a-paper-claim.md
      - Add a readout variant: howto/add-a-readout-variant.md
      - Add a preset: howto/add-a-preset.md
      - Run on Ray: howto/run-on-ray.md
      - Move an unfinished sweep: howto/move-an-unfinished-sweep.md
      - Introspect your own network: howto/introspect-your-own-network.md
      - Introspect a Stable-Baselines3 policy: howto/introspect-an-sb3-policy.md
      - Use a finished run: howto/use-a-finished-run.md
  - Reference:
      - Command line: reference/cli.md
      - Python API:
          - Overview: reference/api/index.md
          - introspect.env: reference/api/env.md
          - introspect.behaviours: reference/api/behaviours.md
          - introspect.introspection: reference/api/introspection.md
          - introspect.choreographer: reference/api/choreographer.md
          - introspect.monitor: reference/api/monitor.md
          - introspect.experiments: reference/api/experiments.md
  - Explanation:
      - The protocol: protocol.md
      - The BBRL baseline study: baseline.md
      - Reproducibility: reproducibility.md
      - Measurements: measurements.md
      - "Results: the paper preset": results-paper.md
      - "Results: the quick preset": results-quick.md
      - "Results: a Stable-Baselines3 learner": sb3-example.md
      - "Experiment 4: the monitor": monitor.md
  - Glossary: glossary.md
  - Developers:
      - Developing introspect: developing.md
      - Architecture: architecture.md
  - Changelog: changelog.md
