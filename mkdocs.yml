site_name: eps_torchrl
site_description: Explicable Policy Search on TorchRL
repo_url: null
docs_dir: docs
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
exclude_docs: |
  notes/
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The method: method.md
  - The domains: domains.md
  - Humans and raters: humans.md
  - Architecture: architecture.md
  - Composing the parts: composing.md
  - Configuration: configuration.md
  - Labelling by people: labelling.md
  - Reproduction: reproduction.md
  - W&B dashboards: wandb.md
  - Performance: performance.md
  - API reference: api.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            members_order: source
            show_if_no_docstring: false
            filters: ["!^_"]
