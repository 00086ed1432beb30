name: tricast
display_name: tricast
visibility: public
contributions:
  commands:
    - id: tricast.surface_widget
      python_name: tricast._napari_widget:SurfaceWidget
      title: Smooth surface (tricast)
    - id: tricast.write_surface
      python_name: tricast._napari_writer:write_surface
      title: Save a surface as a PLY, STL or OBJ mesh (tricast)
  widgets:
    - command: tricast.surface_widget
      display_name: Smooth surface
  writers:
    - command: tricast.write_surface
      layer_types: ["surface"]
      filename_extensions: [".ply", ".stl", ".obj"]
      display_name: tricast mesh
