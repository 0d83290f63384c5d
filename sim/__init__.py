"""diffbot's simulation side: MuJoCo world, camera, tag decoding, control, logging."""
