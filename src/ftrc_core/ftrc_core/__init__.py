"""ftrc_core: the ROS-free core of the FTRC-P reference implementation.

Usevitch & Panagou, "Resilient Finite-Time Consensus: A Discontinuous
Systems Perspective", ACC 2020.  Filtering and update law
(:mod:`.protocol`), g functions (:mod:`.gfunctions`), graphs and exact
robustness (:mod:`.graphs`, :mod:`.robustness`), adversary signals
(:mod:`.signals`), scenario files (:mod:`.scenario`), the reference
simulator (:mod:`.simulator`) and trajectory analysis (:mod:`.analysis`).
No module here imports ROS or bag code.
"""

from __future__ import annotations

__version__ = '0.1.0'
