"""Thin command-line tools over the library: each parses arguments, calls the public API, and reports."""
