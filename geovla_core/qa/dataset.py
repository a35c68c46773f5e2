"""A torch ``Dataset`` over a Geo-QA directory: the paper's D_geo = {(I_i, Q_i, A_i, T_i, r_i)}.

Each item is a dict::

    {"image": np.ndarray (H, W, 3) uint8 RGB, "question": str, "answer": str,
     "text": str (= answer, the contrastive text T), "category": str, "id": str}

Images are decoded lazily, one per ``__getitem__``; the records are validated once on construction.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

import numpy as np
from PIL import Image, UnidentifiedImageError
from torch.utils.data import Dataset

from ..errors import DatasetError
from .records import QARecord, read_records, resolve_records_path

__all__ = ["GeoQADataset", "load_image"]


def load_image(path: Path) -> np.ndarray:
    """An image file as an (H, W, 3) uint8 RGB array; a clear error for a missing or broken file."""
    try:
        with Image.open(path) as im:
            arr = np.asarray(im.convert("RGB"), dtype=np.uint8)
    except FileNotFoundError:
        raise DatasetError(f"{path}: image file missing") from None
    except (UnidentifiedImageError, OSError) as exc:
        raise DatasetError(f"{path}: cannot decode image ({exc})") from None
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise DatasetError(f"{path}: expected an (H, W, 3) image, got shape {arr.shape}")
    return arr


class GeoQADataset(Dataset):
    """Geo-QA samples of one directory (or one JSONL file inside its root).

    Arguments:
        path: the dataset directory (holding ``geo_qa.jsonl`` and ``map_qa_images/``) or the JSONL file.
        categories: keep only these categories (default: all records).
        check_images: verify on construction that every image exists (default True).
    """

    def __init__(self, path: str | Path, *, categories: Iterable[str] | None = None, check_images: bool = True):
        self.file, self.root = resolve_records_path(path)
        records = read_records(self.file, check_images=check_images)
        if categories is not None:
            wanted = set(categories)
            records = [r for r in records if r.category in wanted]
        self.records: list[QARecord] = records

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not -len(self.records) <= index < len(self.records):
            raise IndexError(f"index {index} out of range for {len(self.records)} Geo-QA samples")
        rec = self.records[index]
        return {
            "image": load_image(self.root / rec.image),
            "question": rec.question,
            "answer": rec.answer,
            "text": rec.text,
            "category": rec.category,
            "id": rec.id,
        }

    @property
    def categories(self) -> list[str]:
        """The category of every record, in order (for samplers that balance categories)."""
        return [r.category for r in self.records]
