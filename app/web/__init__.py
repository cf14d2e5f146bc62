"""The web side: lesson pages (``lessons``), markdown with offline math (``markdown_math``).

Rendering here is plain functions of the sources (no FastAPI), so the server, the CLI and the
tests all produce the same pages.
"""
