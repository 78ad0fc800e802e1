"""Training data: procedural displacement maps and canonical-frame facts."""
