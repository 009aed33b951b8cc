"""The track wing: detections -> tracks with stable ids.

``Tracker`` (tracker.py) holds the explicit track states and the association steps; ``BoxKalmanBank``
(box_filter.py) is its Kalman filter on boxes; cost.py holds the association costs (IoU, the partial-box
cost). Details: docs/tracking.md.

Exports to the other wings: ``RECOVERY_ON``, the recovery stage's settings as ``hoe-infer --track-recovery``
turns it on (the live node's ``track_recovery`` parameter uses the same); the hall (pipeline.py, cli.py) uses
Tracker and TrackerConfig (tracker.py).
"""

from runtime import lazy_exports  # noqa: E402

__getattr__, __all__ = lazy_exports(__name__, {"RECOVERY_ON": "runtime.track.tracker"})
