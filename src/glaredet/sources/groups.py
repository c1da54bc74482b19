"""Groups of frames that must stay in one fold, and folds that never split a group.

Frames are grouped when they are versions of one original or frames of one clip, so that
no fold tests on what another trained on:

- Roboflow's exports name each version ``ORIGINAL_jpg.rf.HASH.jpg``: the part before
  ``_jpg.rf.`` / ``_png.rf.`` (or ``.rf.``) is the original (:func:`original_name`);
- screen captures of a video, ``Screenshot-N-...``: consecutive numbers are neighbouring
  frames. A run of numbers with gaps of at most ``SCREENSHOT_GAP`` is one clip unless two
  neighbours look unalike: the mean absolute difference of their 24x24 grey thumbnails
  (the smaller of as-is and mirrored, over their versions) above ``CLIP_CUT`` grey levels
  starts a new group. On headlights-sun the median neighbours' difference is 12.4 and a
  cut at 25 leaves 53 groups, the largest 74 of 615 frames (without cuts one run holds
  420: no 8 folds could keep it whole);
- files with identical content (their SHA-256);
- with ``by_folder``, the frames of one folder (a folder of glare-free frames holds the
  frames of one drive or camera).
"""

from __future__ import annotations

import hashlib
import itertools
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "CLIP_CUT",
    "SCREENSHOT_GAP",
    "file_digest",
    "group_frames",
    "grouped_folds",
    "original_name",
]

SCREENSHOT_GAP = 2
CLIP_CUT = 25.0
THUMB = 24
_RF = re.compile(r"^(?P<orig>.+?)(?:_(?:jpg|jpeg|png|bmp))?\.rf\.[0-9a-f]+$", re.IGNORECASE)
_SHOT = re.compile(r"^Screenshot-(?P<n>\d+)-", re.IGNORECASE)


def original_name(stem: str) -> str:
    """The original a Roboflow version was made from (the stem itself otherwise).

    >>> original_name("Screenshot-100-_png.rf.4c7ca09348450d81578a6c25355b94d4")
    'Screenshot-100-'
    >>> original_name("try_001")
    'try_001'
    """
    m = _RF.match(stem)
    return m.group("orig") if m else stem


class _Union:
    def __init__(self, items: Sequence[str]) -> None:
        self.parent = {i: i for i in items}

    def find(self, i: str) -> str:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def join(self, a: str, b: str) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[max(ra, rb)] = min(ra, rb)


def file_digest(path: Path) -> str:
    """The hex SHA-256 of a file's bytes (identical files have identical digests)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _thumb(path: Path) -> np.ndarray:
    """``(THUMB, THUMB) float32`` grey thumbnail of an image file."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("L").resize((THUMB, THUMB)), np.float32)


def _unalike(a: Sequence[np.ndarray], b: Sequence[np.ndarray]) -> float:
    """The smallest mean absolute difference between a thumbnail of ``a`` and one of ``b``,
    as is or mirrored (Roboflow flipped some versions)."""
    return min(float(np.abs(x - z).mean()) for x in a for y in b for z in (y, y[:, ::-1]))


def _join_clips(u: _Union, shots: list[tuple[int, str]], paths: Mapping[str, Path]) -> None:
    """Join neighbouring screen captures of one clip (see the module)."""
    by_number: dict[int, list[str]] = {}
    for n, i in shots:
        by_number.setdefault(n, []).append(i)
    thumbs = {n: [_thumb(paths[i]) for i in ids] for n, ids in by_number.items()}
    for ids in by_number.values():
        for i in ids[1:]:
            u.join(ids[0], i)
    numbers = sorted(by_number)
    for n0, n1 in itertools.pairwise(numbers):
        if n1 - n0 <= SCREENSHOT_GAP and _unalike(thumbs[n0], thumbs[n1]) <= CLIP_CUT:
            u.join(by_number[n0][0], by_number[n1][0])


def group_frames(
    paths: Mapping[str, Path],
    by_content: bool = True,
    by_folder: bool = False,
    digests: Mapping[str, str] | None = None,
) -> dict[str, str]:
    """Frame id -> group id (the smallest frame id of its group), for frames given as id ->
    file. Joins the versions of one original, the screen captures of one clip, (with
    ``by_content``) identical files and (with ``by_folder``) the frames of one folder.
    ``digests``: the files' :func:`file_digest` by id, where the caller has them already."""
    ids = sorted(paths)
    u = _Union(ids)
    first: dict[str, str] = {}
    shots: list[tuple[int, str]] = []
    for i in ids:
        stem = Path(i).name
        key = original_name(stem)
        first.setdefault(key, i)
        u.join(first[key], i)
        m = _SHOT.match(key)
        if m:
            shots.append((int(m.group("n")), i))
        digest = digests[i] if digests is not None else file_digest(paths[i])
        keys = ["sha:" + digest] if by_content else []
        keys += ["dir:" + str(paths[i].parent)] if by_folder else []
        for k in keys:
            first.setdefault(k, i)
            u.join(first[k], i)
    _join_clips(u, shots, paths)
    return {i: u.find(i) for i in ids}


def grouped_folds(groups: Mapping[str, str], k: int, seed: int = 0) -> list[list[str]]:
    """``k`` folds of the ids of ``groups`` (id -> group) in which no group is split: the
    groups, in a seeded order, largest first, each go to the fold that holds fewest ids so
    far. Each fold's ids are sorted.

    >>> grouped_folds({"a": "a", "b": "a", "c": "c", "d": "d"}, 2)
    [['a', 'b'], ['c', 'd']]
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    members: dict[str, list[str]] = {}
    for i, g in sorted(groups.items()):
        members.setdefault(g, []).append(i)
    order = sorted(members)
    perm = np.random.default_rng(seed).permutation(len(order))
    shuffled = [order[j] for j in perm]
    shuffled.sort(key=lambda g: -len(members[g]))  # stable: the seeded order within a size
    folds: list[list[str]] = [[] for _ in range(k)]
    for g in shuffled:
        smallest = min(range(k), key=lambda f: (len(folds[f]), f))
        folds[smallest].extend(members[g])
    return [sorted(f) for f in folds]
