#!/usr/bin/env python3
"""Check the simulator against the authors' MATLAB code: FTRC.m of jusevitch/FTRC run under GNU Octave.

Runs FTRC(args) from --authors DIR (a checkout of jusevitch/FTRC) through tools/octave/ftrc_record.m,
replays the same run in the simulator (same graph, n, F, alpha, dt, g, dead zone, initial states; the
misbehaving agents' recorded paths as trace signals) and compares V(t) at every sample
(docs/octave_compare.md; the work is in ftrc_cli.octave_compare).

examples:
  octave_compare.py --authors ~/src/FTRC                    # n = 15, the 11-circulant, FTRC.m's 50000 steps
  octave_compare.py --authors ~/src/FTRC --steps 5000 --seed 1 --json
  octave_compare.py --authors ~/src/FTRC --from-record out/octave_compare/20261214T194000Z

exit codes: 0 V(t) equal within --tolerance at every sample, 1 not, 2 bad input (no FTRC.m, no octave-cli).
"""

from __future__ import annotations

from ftrc_cli.octave_compare import main

if __name__ == '__main__':
    raise SystemExit(main())
