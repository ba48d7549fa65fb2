"""Stationery of the study scenes: the black and the yellow book.

A book lies flat, its spine along its +x edge: a cover box with a cream page block showing
on the other three sides. It is 10.5 x 6.6 cm, 3 cm thick (a pocket book), so fingers
close across its width.
"""

from __future__ import annotations

from vlcp_gym.objects.shapes import _box, make_model

PAGES = (0.93, 0.9, 0.8, 1)


def book(size, cover_rgba, spine_rgba):
    sx, sy, sz = (s / 2 for s in size)
    board = 0.002

    def build(body, name):
        # One collider for the whole book; covers, spine and pages are its skin.
        _box(body, f"{name}_block", (sx, sy, sz), rgba=PAGES)
        for sign in (-1, 1):
            _box(
                body,
                f"{name}_cover{sign:+d}",
                (sx + 0.001, sy + 0.001, board / 2),
                (0, 0, sign * (sz - board / 2 + 0.0005)),
                cover_rgba,
                collide=False,
            )
        _box(
            body,
            f"{name}_spine",
            (board / 2, sy + 0.001, sz + 0.0005),
            (sx - board / 2 + 0.0008, 0, 0),
            spine_rgba,
            collide=False,
        )
        _box(
            body, f"{name}_title", (sx * 0.5, sy * 0.12, 0.0005), (-sx * 0.1, 0, sz + 0.0012), spine_rgba, collide=False
        )

    return build, (sx, sy, sz)


MODELS = [
    make_model("black_book", 0.2, book((0.105, 0.066, 0.03), (0.08, 0.08, 0.09, 1), (0.55, 0.45, 0.2, 1))),
    make_model("yellow_book", 0.2, book((0.105, 0.066, 0.03), (0.95, 0.8, 0.12, 1), (0.55, 0.35, 0.05, 1))),
]
