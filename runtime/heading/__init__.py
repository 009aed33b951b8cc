"""The heading wing: per track, each frame's Part-HOE estimate -> the filtered heading and its 1-sigma.

temporal.py holds the steps every filter shares (the paper's confidence gate, the circular Kalman filter, the
gate + filter's update / coast / reset); grid_filter.py the histogram filter over heading x turn rate on the
model's 72 bins (the default); temporal_filters.py the choices (``paper``, ``delayed``, ``kalman``, ``grid``,
``raw``), their protocol ``HeadingSmoother`` and ``make_smoother``, and the per-model settings read from the
ONNX metadata (``grid_settings``). Details: docs/heading_filter.md.

Exports to the other wings: the default filter and the choices (``DEFAULT_TEMPORAL``, ``TEMPORAL_FILTERS``: the
live node's parameter defaults to them).
"""


# The exports load their module on first use (PEP 562), so importing one name does not import the whole
# wing (filterpy is imported only when a filter is made).
from runtime import lazy_exports  # noqa: E402

__getattr__, __all__ = lazy_exports(__name__, {
    "DEFAULT_TEMPORAL": "runtime.heading.temporal_filters",
    "TEMPORAL_FILTERS": "runtime.heading.temporal_filters",
})
