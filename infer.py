#!/usr/bin/env python
"""Run a trained segtrack checkpoint on a video, image folder or dataset (= ``segtrack track``).

    python infer.py --checkpoint CKPT --source PATH --out DIR [--tracker YAML] [--seqmap FILE]
                    [--window T] [--device cpu|cuda] [--half] [--png] [--no-video]
                    [--trajectories] [--overwrite] [--max-frames N]

``python infer.py --help`` lists every option.
"""

from __future__ import annotations

import sys

from segtrack.cli import main

if __name__ == "__main__":
    sys.exit(main(["track", *sys.argv[1:]]))
