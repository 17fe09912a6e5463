"""Characterisation of a lab's own modules: from freshly printed specimens to a module library.

What a lab does first with MuA-Ori, as the paper did: inflate and deflate each specimen of a
module type a few times, read off the snap thresholds and the cavity's pressure-volume
curve, and drive everything else with those numbers. One module a job:

- `protocol`: the safe adaptive protocol (fill, then inflate past every expected outward snap
  by a margin, reverse, deflate past every inward one; never past a limit), as pure logic;
- `session`: runs the protocol on one specimen after another through a scene (simulator,
  serial twins or hardware), one bag per specimen, telling the operator when to swap;
- `specimen_log`: one specimen's bag read back: the estimator's snaps (tube-corrected, as
  `muaori replay` does), the cavity pressure and volume of every sample, its branches;
- `fits`: thresholds and cavity curves per module type from every specimen and cycle;
- `key_poses`: the key configurations A-F from a tip-tracking CSV, where the lab has one;
- `measured_library`: the library written with `source: measured` and its provenance;
- `figure`: the paper-style pressure-volume figure with the table of fitted numbers.
"""
