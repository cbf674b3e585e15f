"""The layered environment model (thesis 5.2): blocking layers I_B, dynamic non-human
foreground filtering with the human appearance mask I_H, and occluders that can themselves be
occluded.  All masks are ``(H, W)`` bool, one per camera; True in I_B means "use the pixel".

- eq 5.7  ``I'_F = I_F AND I_H``: foreground that does not look human is removed;
- eq 5.8  ``I'_B = I_B AND NOT(I_F XOR I'_F)``: and blocked, since it may hide the person;
- eq 5.9  ``I''_B = I'_B OR I'_F``: human-looking foreground is never blocked, so a person in
  front of a marked table (arms above it) is still seen.

The tracker then masks both I'_F and its projections with I''_B (eqs 5.5-5.6).
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError


def environment_layers(foreground: list[np.ndarray], human: list[np.ndarray],
                       blocking: list[np.ndarray] | None = None,
                       occluded_occluders: bool = True) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Eqs 5.7-5.9 per camera: ``(I'_F, I''_B)`` from I_F, I_H and the static I_B (all pixels
    usable if None).  ``occluded_occluders=False`` stops after eq 5.8."""
    if len(human) != len(foreground) or (blocking is not None and len(blocking) != len(foreground)):
        raise InputError(f"{len(foreground)} foreground masks but {len(human)} appearance masks"
                         + ("" if blocking is None else f" and {len(blocking)} blocking layers"))
    fg_out, block_out = [], []
    for c, (f, h) in enumerate(zip(foreground, human)):
        f, h = np.asarray(f, bool), np.asarray(h, bool)
        b = np.ones_like(f) if blocking is None else np.asarray(blocking[c], bool)
        if h.shape != f.shape or b.shape != f.shape:
            raise InputError(f"camera {c}: masks of sizes {f.shape}, {h.shape}, {b.shape} do not match")
        f2 = f & h                                   # 5.7
        b2 = b & ~(f ^ f2)                           # 5.8
        if occluded_occluders:
            b2 = b2 | f2                             # 5.9
        fg_out.append(f2)
        block_out.append(b2)
    return fg_out, block_out
