name: tricast
display_name: tricast
visibility: public
contributions:
  commands:
    - id: tricast.surface_widget
      python_name: tricast._napari_widget:SurfaceWidget
      title: Smooth surface (tricast)
  widgets:
    - command: tricast.surface_widget
      display_name: Smooth surface
