# The npe2 manifest of vicinity's napari plugin (python/vicinity/_napari.py); pyproject.toml
# names it under the napari.manifest entry point.
name: vicinity
display_name: Vicinity shading
contributions:
  commands:
    - id: vicinity.read
      python_name: vicinity._napari:get_reader
      title: Open a volume with vicinity (NRRD, NIfTI, MetaImage, DICOM)
    - id: vicinity.widget
      python_name: vicinity._napari:Widget
      title: Vicinity shading
  readers:
    - command: vicinity.read
      filename_patterns: ["*.nrrd", "*.nhdr", "*.nii", "*.nii.gz", "*.hdr", "*.mha", "*.mhd"]
      accepts_directories: true
  widgets:
    - command: vicinity.widget
      display_name: Vicinity shading
