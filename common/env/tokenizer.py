"""Mission text -> fixed-length token ids, with a fixed, versioned vocabulary.

The vocabulary is written out rather than derived from the templates, so that a change of
the templates cannot silently renumber the words a trained model knows; a test checks that
it covers every template word. Bump VOCAB_VERSION whenever VOCAB changes.

Text is lowercased and split on whitespace and punctuation; an unknown word becomes UNK_ID,
a mission longer than MAX_TOKENS is truncated, a shorter one is padded with PAD_ID.
"""

from __future__ import annotations

import re
from functools import lru_cache

import numpy as np

VOCAB_VERSION = 1

VOCAB: tuple[str, ...] = (
    "<pad>", "<unk>",
    # template words
    "and", "bring", "fetch", "find", "from", "get", "go", "in", "me", "on", "pick",
    "please", "switch", "the", "to", "turn", "up",
    # rooms ("living room" is two words)
    "living", "room", "kitchen", "bedroom", "bathroom",
    # appliances
    "light", "tv",
    # objects and colours
    "pen", "book", "cup", "bowl", "shirt",
    "red", "green", "blue", "yellow", "purple",
)
PAD_ID = 0
UNK_ID = 1
VOCAB_SIZE = len(VOCAB)
MAX_TOKENS = 12
"""The longest template gives 10 words ("go to the living room and get the purple shirt")."""

_IDS = {word: i for i, word in enumerate(VOCAB)}
_SPLIT = re.compile(r"[^a-z0-9]+")  # so "<pad>" in a text is just an unknown word


@lru_cache(maxsize=4096)
def _encode(mission: str) -> bytes:
    words = [w for w in _SPLIT.split(mission.lower()) if w][:MAX_TOKENS]
    ids = [_IDS.get(w, UNK_ID) for w in words]
    return bytes(ids + [PAD_ID] * (MAX_TOKENS - len(ids)))


def encode(mission: str) -> np.ndarray:
    """Token ids, uint8, shape (MAX_TOKENS,). A fresh array each call (callers may write)."""
    return np.frombuffer(_encode(mission), dtype=np.uint8).copy()


def decode(ids: np.ndarray) -> str:
    """The words of `ids`, PAD dropped (for logs and tests)."""
    return " ".join(VOCAB[i] for i in ids if i != PAD_ID)
