"""Dataset presets for the converters (camera intrinsics, depth limit), e.g. `flyingthings3d`."""
