"""Detail maps in the canonical frame: their conventions and checks, image operations, regions, wrinkle lines, skin detail."""
