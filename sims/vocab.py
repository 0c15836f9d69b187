"""SPARTAN and SARAS label vocabularies, shipped as data (``sims/assets/vocab_*.json``).

Triplets are <instrument, verb, target>. Instruments: left arm, right arm.
Verbs: reach, grasp, release. Targets: the paper's 13 (each coloured ring,
each coloured peg, the black peg, outside, inside/centre, left arm, right arm).
The model predicts per arm a verb in ``VERBS + null`` and a target in
``TARGETS + null``; the null id (last) means the arm is idle.
"""

from __future__ import annotations

import json
import os

INSTRUMENTS = ("left_arm", "right_arm")
VERBS = ("reach", "grasp", "release")
TARGETS = (
    "red_ring",
    "green_ring",
    "blue_ring",
    "yellow_ring",
    "red_peg",
    "green_peg",
    "blue_peg",
    "yellow_peg",
    "black_peg",
    "outside",
    "inside",
    "left_arm",
    "right_arm",
)
NULL_VERB = len(VERBS)  # 3
NULL_TARGET = len(TARGETS)  # 13
PHASES = (
    "random configuration",
    "all rings on the green peg",
    "two rings on the red peg, two on the blue peg",
    "all rings at the board centre",
    "one ring on each coloured peg",
    "all rings outside the board",
)
N_PHASES = len(PHASES)

T_RING = {c: TARGETS.index(f"{c}_ring") for c in ("red", "green", "blue", "yellow")}
T_PEG = {c: TARGETS.index(f"{c}_peg") for c in ("red", "green", "blue", "yellow", "black")}
T_OUTSIDE, T_INSIDE = TARGETS.index("outside"), TARGETS.index("inside")
T_ARM = (TARGETS.index("left_arm"), TARGETS.index("right_arm"))

# SARAS actions (paper section II-B); MS = master (surgeon) arm, AS = assistant arm.
SARAS_ACTIONS = (
    "A01 MS moves to the ring",
    "A02 MS picks the ring",
    "A03 MS moves the ring to the exchange area",
    "A04 AS moves toward the ring",
    "A05 AS grasps the ring and MS leaves the ring",
    "A06 AS moves the ring to the target",
    "A07 AS releases the ring",
    "A08 AS moves back to the starting position",
)
SARAS_PHASES = ("surgeon", "cooperation", "execution")


def all_triplets() -> list[tuple[int, int, int]]:
    """Every <instrument, verb, target> an operator can produce (ids), in a fixed order."""
    out = []
    for i in range(len(INSTRUMENTS)):
        for v in range(len(VERBS)):
            for t in range(len(TARGETS)):
                if t == T_ARM[i]:
                    continue  # an arm never reaches for or releases to itself
                if v == VERBS.index("grasp") and t >= T_RING["yellow"] + 1:
                    continue  # one grasps rings only
                out.append((i, v, t))
    return out


TRIPLETS = tuple(all_triplets())
TRIPLET_INDEX = {t: k for k, t in enumerate(TRIPLETS)}


def triplet_name(k: int) -> str:
    """``<instrument,verb,target>`` of triplet id ``k``."""
    i, v, t = TRIPLETS[k]
    return f"<{INSTRUMENTS[i]},{VERBS[v]},{TARGETS[t]}>"


def as_dict() -> dict:
    return {
        "instruments": list(INSTRUMENTS),
        "verbs": list(VERBS),
        "targets": list(TARGETS),
        "null_verb": NULL_VERB,
        "null_target": NULL_TARGET,
        "phases": list(PHASES),
        "triplets": [
            {
                "id": k,
                "instrument": i,
                "verb": v,
                "target": t,
                "name": triplet_name(k),
            }
            for k, (i, v, t) in enumerate(TRIPLETS)
        ],
        "saras_actions": list(SARAS_ACTIONS),
        "saras_phases": list(SARAS_PHASES),
    }


VOCAB_PATH = os.path.join(os.path.dirname(__file__), "assets", "vocab.json")


def load() -> dict:
    """The shipped vocabulary file (names and ids)."""
    with open(VOCAB_PATH) as f:
        return json.load(f)


if __name__ == "__main__":
    with open(VOCAB_PATH, "w") as f:
        json.dump(as_dict(), f, indent=1)
    print("wrote", VOCAB_PATH, len(TRIPLETS), "triplets")
