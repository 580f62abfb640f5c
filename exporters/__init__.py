"""Exporters: write a ``simdiff.Motion`` as USD (UsdSkel), BVH, NPZ or a preview. They never import the model."""
