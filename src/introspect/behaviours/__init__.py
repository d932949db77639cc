"""Stage 2: the reactive behaviours (feature network + heads), staged behaviour cloning, shipped weights."""
