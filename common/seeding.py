"""Participant codes, run seeds and seed streams, shared by every layer that draws at random.

A participant session (``soclab.experiment.plan``) and a study file's trials
(``soclab.levels.study``) must meet the same seeds and orders for the same code, so
the rules live here, once, below both.

Run seeds come from ``SeedSequence([master, session, order, *code])`` (docs/design.md
§3), where ``code`` is the *whole* participant code, one number per character: the
same code, session and position always meet the same disturbance, no two positions
share one, and no two codes share one. Codes are case-sensitive and used exactly as
typed (``P001`` and ``p001`` are two participants). Only the counterbalancing cell
(the level order) comes from the code's number, so the balanced Latin square stays
balanced over consecutive numbers whatever letters a lab uses.
"""

from __future__ import annotations

import hashlib
import re

import numpy as np
from soclab.common.errors import BadInput

CODE_PATTERN = re.compile(r"^[A-Za-z0-9_-]{2,32}$")
#: Master seed of participant sessions and of the paper study unless one is given.
DEFAULT_MASTER_SEED = 2021


def stream_seed(seed: np.random.SeedSequence, stream: int) -> np.random.SeedSequence:
    """A fixed child of ``seed`` for one random stream (the engine's drift and noise, the agent's).

    Built from entropy, spawn key and pool size rather than ``seed.spawn()``, whose
    result depends on how often the sequence was spawned before: resetting twice with
    the same SeedSequence object must meet the same draws.
    """
    return np.random.SeedSequence(
        seed.entropy, spawn_key=(*seed.spawn_key, stream), pool_size=seed.pool_size
    )


def validate_code(code: str) -> str:
    """A pseudonymous participant code: 2-32 letters, digits, '_' or '-', matched in full.

    ``fullmatch``: with ``match``, ``$`` also matches before a trailing newline, so
    ``"P001\n"`` would pass and be stored as a different participant.
    """
    if not isinstance(code, str) or not CODE_PATTERN.fullmatch(code):
        raise BadInput(
            f"--participant {code!r}: a participant code is 2-32 letters, digits, '_' or '-' "
            "(pseudonymous; never a name)"
        )
    return code


def participant_number(code: str) -> int:
    """The number in a code like 'P017' (17); codes without digits hash to a number."""
    digits = re.findall(r"\d+", code)
    if digits:
        return int(digits[-1])
    return int.from_bytes(hashlib.sha256(code.encode()).digest()[:4], "big")


def balanced_latin_square(n: int) -> list[list[int]]:
    """Rows of a balanced Latin square over n conditions (2n rows when n is odd)."""
    if n < 1:
        raise ValueError("need at least one condition")
    first = [0]
    lo, hi = 1, n - 1
    for k in range(1, n):
        if k % 2 == 1:
            first.append(lo)
            lo += 1
        else:
            first.append(hi)
            hi -= 1
    rows = [[(c + r) % n for c in first] for r in range(n)]
    if n % 2 == 1:
        rows += [row[::-1] for row in rows]
    return rows


def code_entropy(code: str) -> list[int]:
    """The whole participant code as numbers, one per character (its code point).

    Injective: two different codes never give the same list, so they never share a
    disturbance schedule (a hash of the code would only make that unlikely).
    """
    return [ord(ch) for ch in validate_code(code)]


def run_seed(master: int, code: str, session: int, order: int) -> int:
    """The seed of one run, from SeedSequence([master, session, order, *code]).

    The code's characters come last, after the fixed fields, so for one master seed
    different (session, order, code) never give the same entropy.
    """
    entropy = [master, session, order, *code_entropy(code)]
    state = np.random.SeedSequence(entropy).generate_state(1, np.uint64)
    return int(state[0] >> np.uint64(1))  # fits a signed 64-bit database column
