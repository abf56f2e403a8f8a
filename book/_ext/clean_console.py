"""Two fixes for errors the theme stack prints in every reader's browser console.

- sphinx-thebe adds its configuration script once per read phase, and Jupyter Book 1
  runs two, so each page declares `const THEBE_JS_URL` twice (a SyntaxError). Scripts
  with the same body are kept once.
- Jupyter Book leaves the theme's `default_mode` empty, which pydata-sphinx-theme
  reports as "invalid theme mode" on a first visit. It is set to "auto" (follow the
  reader's system setting), the theme's own intended default. (sphinx-book-theme
  refuses `default_mode` as a theme option, so it is set in each page's context.)
"""

from __future__ import annotations


def clean_page(app, pagename, templatename, context, doctree) -> None:
    if not context.get("default_mode"):
        context["default_mode"] = "auto"
    seen, kept = set(), []
    for script in context.get("script_files", []):
        # The same script added twice may differ in its priority, and an inline one
        # may have None or "" for its file name.
        attributes = getattr(script, "attributes", None) or {}
        key = (str(getattr(script, "filename", script) or ""), tuple(sorted(attributes.items())))
        if key not in seen:
            seen.add(key)
            kept.append(script)
    context["script_files"] = kept


def setup(app):
    app.connect("html-page-context", clean_page, priority=900)  # after the themes have filled the context
    return {"parallel_read_safe": True, "parallel_write_safe": True}
