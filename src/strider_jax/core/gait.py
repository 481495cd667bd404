"""The walk's path rule: which leg swings at each step (docs/model.md, "Walking").

Pure Python, so a sweep spec's ``[walk]`` table is checked by the same rule that the 3D
walk (:mod:`strider_jax.crosscheck.walk`) follows.
"""

from __future__ import annotations

from strider_jax.core.config import is_integer

__all__ = ["PATH_WORDS", "path_letters"]

PATH_WORDS: tuple[str, ...] = ("straight", "left", "right")
"""Named paths: ``straight`` = ``L R L R ...``, ``left`` = ``L L ...``, ``right`` = ``R R ...``."""


def path_letters(path: str, steps: int) -> str:
    """The swing-leg letters of steps 2..N (``steps - 1`` letters of ``L``/``R``).

    Args:
        path: ``straight``, ``left``, ``right`` or a sequence of ``L``/``R`` letters
            (case-insensitive), one per step after the first (extra letters are unused).
        steps: number of steps ``N >= 1``.

    Raises:
        ValueError: ``N < 1``, an unknown word or letter, or a sequence shorter than N - 1.
    """
    if not (is_integer(steps) and steps >= 1):
        raise ValueError(f"steps = {steps!r} is invalid; allowed: int >= 1")
    n = steps - 1
    if not isinstance(path, str):
        raise ValueError(f"path = {path!r} is invalid; allowed: straight|left|right or L/R "
                         "letters")
    word = path.strip().lower()
    if word == "straight":
        return "".join("LR"[i % 2] for i in range(n))
    if word in ("left", "right"):
        return word[0].upper() * n
    letters = word.upper()
    if not letters or set(letters) - {"L", "R"}:
        raise ValueError(f"path = {path!r} is invalid; allowed: straight|left|right or a "
                         "sequence of L/R letters (one per step after the first)")
    if len(letters) < n:
        raise ValueError(f"path = {path!r} has {len(letters)} letters; {steps} steps need "
                         f"{n} (one per step after the first)")
    return letters[:n]
