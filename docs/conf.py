"""Sphinx configuration of the rbs-testbed documentation (``python -m sphinx -W docs
docs/_build``; the pages are Markdown, through MyST)."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "docs")]

project = "rbs-testbed"
author = "the rbs-testbed developers"
copyright = "2026, the rbs-testbed developers"
extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.viewcode",
]
myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3  # GitHub's anchors for the headings, as the README links them
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build", "_generated"]  # pictures and the runs they come from
html_theme = "alabaster"
html_title = "rbs-testbed"
html_theme_options = {
    "description": "Fault diagnosis of a hybrid electric vehicle's regenerative braking, on "
    "real CAN frames",
    "fixed_sidebar": True,
    "page_width": "1180px",
    "sidebar_width": "240px",
}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {
    "members": True,
    "show-inheritance": True,
    # scikit-learn's own, on every estimator
    "exclude-members": "set_fit_request, set_predict_request, set_score_request, "
    "set_transform_request, set_output, set_params, get_params, get_metadata_routing",
}
default_role = "code"  # `name` in a docstring is code, as in the sources
nitpicky = False
suppress_warnings = ["myst.header"]


# -- pictures drawn at build time (docs/pictures.py) ---------------------------------------


def setup(app):
    import pictures

    app.connect("builder-inited", lambda app: pictures.draw())
