"""File formats, read and written without Blender: PNG, detail-map files, bakes, glTF meshes, capture streams, safe file access, pictures of maps (preview)."""
