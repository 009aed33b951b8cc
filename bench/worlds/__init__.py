"""Generated inputs with their ground truth, for the benchmarks (never imported by ``runtime``).

- ``blobs``: walkers in a band as background subtraction sees them (tracking scene set 1);
- ``ground``: people on a perspective ground plane with occluders and false detections (set 2);
- ``crowd``: a social-force crowd through the project's camera model, or real trajectory files (set 3);
- ``detector_noise``: the false boxes and the frame's closing step that ``ground`` and ``crowd`` share;
- ``heading_clips``: the temporal benchmark's seeded clips (walks, turns, spins, approach and leave);
- ``following``: the robot-person-following world (person paths, the robot's controller, HOE noise).
"""
