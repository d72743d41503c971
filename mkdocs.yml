# The API reference and the user guides: `pip install -e ".[docs]" && mkdocs build --strict`
# (CI runs it, so a broken reference fails); the site is written to site/ (not in git).
site_name: kalicalib
site_description: Basketball court registration from broadcast frames
docs_dir: docs
site_dir: site
strict: true
validation:  # with strict, a broken link or anchor fails the build
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
theme:
  name: mkdocs
exclude_docs: |
  scripts/
  *.csv
nav:
  - Home: index.md
  - Guides:
      - Registration pipeline: REGISTRATION.md
      - The bundled model: MODEL.md
      - Video: VIDEO.md
      - Batches and clusters: BATCH.md
      - Venue adaptation: ADAPT.md
      - Review and corrections: REVIEW.md
      - Synthetic data: SYNTHETIC.md
      - Speed on CPU: SPEED.md
      - Reliability and hostile input: RELIABILITY.md
  - API reference:
      - Registrar and Registration: api/registration.md
      - Camera: api/camera.md
      - Courts and keypoint grids: api/court.md
      - Homography: api/homography.md
      - The official metric: api/metric.md
      - Challenge files: api/challenge.md
      - Synthetic rendering: api/synthetic.md
      - Video: api/video.md
      - Venue adaptation: api/adapt.md
      - Drawing: api/viz.md
      - Errors and files: api/errors.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false  # the types are in the signatures
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - tables
