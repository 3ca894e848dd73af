site_name: jaxnodule
site_description: >-
  Jitted, differentiable JAX model of contractile cell layers forming nodules
  (Tárnoki-Zách et al.), plus the 1D self-tensioned Maxwell fluid.
docs_dir: docs
site_dir: site
# Not deployed anywhere: keep links relative so the built site works from disk.
use_directory_urls: true

theme:
  name: material
  font: false          # no Google Fonts request: the site works offline
  features:
    - navigation.sections
    - navigation.indexes
    - toc.follow
    - content.code.copy

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

exclude_docs: |
  hooks.py
  griffe_roles.py

hooks:
  - docs/hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  # "Smart" emphasis: a star inside or after a word (F*, σ*(ρ), ℓ*) is a literal, not
  # the start of an emphasis, so "(F^t − F*)/F*" renders as written.
  - pymdownx.betterem:
      smart_enable: all
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # Static analysis of the source tree (nothing is imported): the repo root holds
          # both packages. Pages name PUBLIC paths only (jaxnodule.simulate, ...);
          # griffe follows the re-exports in the curated __init__s.
          paths: [.]
          options:
            # Sphinx roles (:func:`x`) in docstrings -> links to public paths.
            extensions:
              - docs/griffe_roles.py:SphinxRoles
            docstring_style: google
            docstring_options:
              # Types live in the signatures (where annotated) and in the prose; most
              # parameters are unannotated, so griffe's missing-type warning is noise.
              warn_missing_types: false
              # Grouped entries such as "rtol, atol: ..." are read by griffe as one
              # unknown parameter named "rtol, atol"; tests/test_docs.py checks instead
              # that every documented name (groups split) is in the signature.
              warn_unknown_params: false
              # A Returns section is one description here, often several lines long;
              # griffe's default would make every line a separate return value.
              returns_multiple_items: false
            docstring_section_style: table
            show_signature: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            line_length: 88
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_object_full_path: false
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_bases: true
            members_order: source
            heading_level: 2
            merge_init_into_class: true
            filters: ["!^_"]
            show_if_no_docstring: false
            show_labels: true

nav:
  - Home: index.md
  - Guide:
      - The particle model: model.md
      - Parameters: parameters.md
      - Continuum model: continuum.md
      - Fitting: fitting.md
      - "Bridge: particle to continuum": bridge.md
      - Scenes: scenes.md
      - Speed and accuracy: speed_accuracy.md
      - Scans on a cluster (Dask): distributed.md
      - Stability: stability.md
      - Architecture: architecture.md
      - "Testing: what each test catches": testing.md
  - API reference:
      - api/index.md
      - Parameters and state: api/parameters.md
      - Energy and mechanics: api/energy.md
      - Equilibrium and minimisers: api/equilibrium.md
      - Geometry: api/geometry.md
      - Simulation: api/simulation.md
      - Observables: api/observables.md
      - Fitting: api/fitting.md
      - Scenes: api/scenes.md
      - Errors: api/errors.md
      - Continuum: api/continuum.md
      - Internal (semi-public): api/internal.md
