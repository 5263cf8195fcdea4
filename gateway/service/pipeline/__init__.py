"""Per superframe, top to bottom: epoch -> presence -> chart -> position -> zones, and what
serves the chart (the model in use, its calibration)."""
