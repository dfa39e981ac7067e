"""Built-in scenes (installed as ``warp_pcisph.scenes``); each module defines ``make_scene()``."""
