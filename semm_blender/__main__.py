"""`python -m semm_blender bake FILE.blend --start S --end E --out DIR [--format exr|png16] [--normals]`."""

from .cli import main

raise SystemExit(main())
