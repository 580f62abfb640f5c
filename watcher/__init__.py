"""The hot-folder daemon ``simdiff-watch``: folder layout, request schema, claims, status and result files."""
