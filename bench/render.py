"""MkDocs hook: the Benchmarks page's tables from bench/results/*.json (placeholder).

``mkdocs.yml`` names this file under ``hooks:``. This placeholder leaves the page unchanged;
the renderer that replaces the ``<!-- bench-results -->`` marker with tables made from the
result files takes its place.
"""


def on_page_markdown(markdown, page, config, files):
    """Return the page's markdown unchanged."""
    return markdown
