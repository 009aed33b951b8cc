"""What the tracking benchmarks share (the commands are ``bench.track_*``).

- ``peers``: the trackers compared in this environment (ours, the pre-issue-15 tracker, two ByteTracks);
- ``boxmot_peers`` and ``boxmot_worker``: boxmot's ByteTrack, OC-SORT and BoT-SORT, run in their own
  environment through a subprocess (boxmot's dependencies clash with the runtime's);
- ``score``: box-level motmetrics and the detection-tied identity scores; ``hota``: HOTA, DetA, AssA (both also
  score ``bench.track_mot``'s MOTChallenge folders, after its MOTChallenge preprocessing).
"""
