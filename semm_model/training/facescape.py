"""Reading FaceScape-format folders of displacement maps, wrinkle-line masks and subject ages.

The layout (as the FaceScape release and the team's sample):

    ROOT/subjects.tsv                 tab-separated, header `id  sex  age` ("-" where unknown)
    ROOT/ID/dpmap/EXPR.png            16-bit displacement map, neutral 32768 (model units on reading)
    ROOT/ID/mask_simp_v6/EXPR.png     wrinkle-line mask, lines non-zero

EXPR is one of the 20 key expressions ("1_neutral" .. "20_brow_lower"; any name variant that
`semm_model.vocabulary.key_expression` accepts, e.g. "smile" or "2"). Files whose names are not key
expressions are ignored. Used by evaluation and training; reads lazily, one map at a time.
"""

from __future__ import annotations

import csv
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import DetailMapError, InputError
from ..io.map_files import read_line_image, read_png16
from ..vocabulary import KEY_EXPRESSIONS, key_expression

DISPLACEMENT_DIR = "dpmap"
LINES_DIR = "mask_simp_v6"
SUBJECTS_TABLE = "subjects.tsv"
KEY_NAMES: tuple[str, ...] = tuple(KEY_EXPRESSIONS)
_UNKNOWN = {"", "-", "na", "nan", "none", "?"}


class Sample(NamedTuple):
    """One map of the folder: subject id, key-expression name, displacement (model units), lines, age."""

    subject: str
    expression: str
    displacement: np.ndarray
    lines: np.ndarray
    age: float | None


def canonical_expression(name: str | int) -> str:
    """The key-expression name ("2_smile") of any variant `key_expression` accepts; InputError otherwise."""
    vector = key_expression(name)
    for full, row in KEY_EXPRESSIONS.items():
        if np.array_equal(row, vector):
            return full
    raise InputError(f"unknown key expression {name!r}")  # unreachable: the 20 rows differ


def _natural_key(text: str) -> tuple:
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", text))


class FaceScapeFolder:
    """A FaceScape-format folder: `subjects`, `age(id)`, `expressions(id)`, `displacement`, `lines`, iteration."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        if not self.root.is_dir():
            raise DetailMapError(f"FaceScape data folder not found: {self.root}; pass a folder holding "
                                 f"ID/{DISPLACEMENT_DIR}/EXPR.png, ID/{LINES_DIR}/EXPR.png and {SUBJECTS_TABLE}")
        self._ages = self._read_table(self.root / SUBJECTS_TABLE)
        self._files: dict[str, dict[str, str]] = {}  # id -> canonical expression -> file stem
        for folder in self.root.iterdir():
            if (folder / DISPLACEMENT_DIR).is_dir():
                found = {}
                for png in (folder / DISPLACEMENT_DIR).glob("*.png"):
                    try:
                        found.setdefault(canonical_expression(png.stem), png.stem)
                    except InputError:
                        continue  # not a key expression
                self._files[folder.name] = found
        if not self._files:
            raise DetailMapError(f"{self.root}: no subject folders with a {DISPLACEMENT_DIR}/ inside; expected "
                                 f"ID/{DISPLACEMENT_DIR}/EXPR.png (e.g. 122/{DISPLACEMENT_DIR}/1_neutral.png)")
        self.subjects: list[str] = sorted(self._files, key=_natural_key)

    @staticmethod
    def _read_table(path: Path) -> dict[str, float | None]:
        if not path.is_file():
            raise DetailMapError(f"subjects table not found: {path}; add a tab-separated {SUBJECTS_TABLE} with "
                                 "the header `id<TAB>sex<TAB>age` and one row per subject ('-' where unknown)")
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f, delimiter="\t"))
            header = [h.strip().lower() for h in (rows[0].keys() if rows else [])]
        if not rows or "id" not in header or "age" not in header:
            raise DetailMapError(f"{path}: needs a header row with the columns id and age (tab-separated), "
                                 f"and at least one subject; got columns {header or 'none'}")
        ages: dict[str, float | None] = {}
        for line, row in enumerate(rows, start=2):
            row = {k.strip().lower(): (v or "").strip() for k, v in row.items() if k is not None}
            value = row.get("age", "")
            if value.lower() in _UNKNOWN:
                ages[row["id"]] = None
                continue
            try:
                ages[row["id"]] = float(value)
            except ValueError:
                raise DetailMapError(f"{path} line {line}: age {value!r} is not a number of years "
                                     "(write '-' where unknown)") from None
        return ages

    def _subject(self, subject: str) -> dict[str, str]:
        subject = str(subject)
        if subject not in self._files:
            raise InputError(f"subject {subject!r} is not in {self.root}; available: {', '.join(self.subjects)}")
        return self._files[subject]

    def _stem(self, subject: str, expression: str | int) -> str:
        files = self._subject(subject)
        name = canonical_expression(expression)
        if name not in files:
            raise DetailMapError(f"{self.root / str(subject) / DISPLACEMENT_DIR}: no map for {name} "
                                 f"(present: {', '.join(self.expressions(subject)) or 'none'})")
        return files[name]

    def age(self, subject: str) -> float | None:
        """The subject's age in years from the table; None where the table says '-' or lacks the subject."""
        self._subject(subject)
        return self._ages.get(str(subject))

    def expressions(self, subject: str) -> list[str]:
        """The key expressions with a displacement map for this subject, in key-expression order."""
        files = self._subject(subject)
        return [n for n in KEY_NAMES if n in files]

    def displacement(self, subject: str, expression: str | int) -> np.ndarray:
        """The displacement map (256, 256) float32 in model units."""
        return read_png16(self.root / str(subject) / DISPLACEMENT_DIR / f"{self._stem(subject, expression)}.png")

    def lines(self, subject: str, expression: str | int) -> np.ndarray:
        """The wrinkle-line mask (256, 256) bool."""
        stem = self._stem(subject, expression)
        path = self.root / str(subject) / LINES_DIR / f"{stem}.png"
        if not path.is_file():
            raise DetailMapError(f"line mask not found: {path}; every {DISPLACEMENT_DIR}/{stem}.png needs a "
                                 f"{LINES_DIR}/{stem}.png beside it (lines non-zero)")
        return read_line_image(path, exact=True)

    def samples(self, subjects: list[str] | None = None) -> Iterator[Sample]:
        """Every (subject, expression, displacement, lines, age), subjects and expressions in order."""
        for s in self.subjects if subjects is None else subjects:
            for e in self.expressions(s):
                yield Sample(s, e, self.displacement(s, e), self.lines(s, e), self.age(s))

    def __iter__(self) -> Iterator[Sample]:
        return self.samples()

    def __len__(self) -> int:
        return sum(len(f) for f in self._files.values())

    def __repr__(self) -> str:
        return f"FaceScapeFolder({str(self.root)!r}: {len(self.subjects)} subjects, {len(self)} maps)"
