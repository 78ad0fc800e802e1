"""Face geometry: the canonical frame's warp, landmark files, the template face, shape-key channels, scans."""
