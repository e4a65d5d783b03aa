"""mj layer."""
