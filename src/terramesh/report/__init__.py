"""Pictures and a self-contained HTML report of a mesh (and of an FE result on it): plan view
(:mod:`.view`), cross-sections (:mod:`.section`), figures (:mod:`.figures`), the page (:mod:`.html`)."""

from terramesh.report.html import make_report, report_dir

__all__ = ["make_report", "report_dir"]
