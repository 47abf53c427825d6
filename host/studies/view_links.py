"""Where a run's view (``canarm view``) lives, for the study reports that link their rows to it.

A study keeps each finished run as ``runs/<id>.npz`` (its trace) beside ``runs/<id>.json``
(its record) and the run's work folder ``runs/<id>/``; ``canarm view STUDY_DIR`` writes each
run's view into ``runs/<id>/view/``. Only names here (no plotting import), so a report can
link its rows without loading what draws them.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["VIEW_DIR", "VIEW_NOTE", "VIEW_REPORT", "study_view_dir", "view_link"]

VIEW_DIR = "view"
VIEW_REPORT = "report.html"
VIEW_NOTE = (
    "Each run's link opens its view (animation and interactive plots), which `canarm view` "
    "of this report's folder writes; a run that kept no trace has none."
)
"""What a study report says of its links."""


def study_view_dir(study: Path, run_id: str) -> Path:
    """The folder ``canarm view STUDY_DIR`` writes run ``run_id``'s view into."""
    return study / "runs" / run_id / VIEW_DIR


def view_link(study: Path, run_id: str) -> str | None:
    """The relative link, from a report in ``study``, to run ``run_id``'s view; None if the
    study keeps no trace of that run (``runs/<id>.npz``), so there is nothing to view."""
    if not (study / "runs" / f"{run_id}.npz").is_file():
        return None
    return f"runs/{run_id}/{VIEW_DIR}/{VIEW_REPORT}"
