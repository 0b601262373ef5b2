"""Pure geometry shared by every layer: rotations and the pinhole camera model."""
