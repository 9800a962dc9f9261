preset: blender
cameras: cameras.yaml
