"""Offline word-level tokenizer with hashed out-of-vocabulary words.

No download, no learned merges: an instruction is lower-cased and split into words
(runs of letters/digits) and single punctuation marks. A word in `BASE_VOCAB` gets its
own id; any other word is hashed with CRC-32 (stable across processes, unlike Python's
salted `hash`) into one of `hash_buckets` shared ids. So an instruction never seen in
training still tokenizes, and two spellings of an unseen word map to ids the backbone
has at least trained on (collisions are the price).

Ids: 0 = padding, 1 = beginning-of-instruction, 2.. = vocabulary, then hash buckets.
"""

from __future__ import annotations

import re
import zlib

import numpy as np

from taoda_policy.errors import TokenizerError

PAD_ID = 0
BOS_ID = 1

BASE_VOCAB: tuple[str, ...] = tuple(
    """
    the a an to of and with on in into from at by for your you it its this that then
    please now use using pick up put place grasp grab take give bring deliver serve
    pour fill wipe clean organize organise arrange tidy restock move lift hold open close
    push pull release drop set carry return stack sort
    left right both two dual arm arms hand hands gripper grippers bimanual each side
    steamer basket bottle fruit apple orange banana tea teapot cup cups green black
    collaborative desktop desk table courier tray plate plates dish water drink
    front back near far top bottom middle center centre over under next between
    """.split()
)
"""Words that get their own id (order is part of the format: append only)."""

_WORD_RE = re.compile(r"[a-z0-9]+|[^\sa-z0-9]")


class Tokenizer:
    """Word-level tokenizer: `encode(text) -> (ids (L,) int64, mask (L,) bool)`.

    max_len: L, tokens per instruction including BOS; longer ones are truncated.
    hash_buckets: ids shared by all out-of-vocabulary words.
    """

    def __init__(self, max_len: int = 12, hash_buckets: int = 256, vocab: tuple[str, ...] = BASE_VOCAB):
        if max_len < 2:
            raise ValueError(f"max_len must be >= 2; got {max_len}")
        if hash_buckets < 1:
            raise ValueError(f"hash_buckets must be >= 1; got {hash_buckets}")
        if len(set(vocab)) != len(vocab):
            raise ValueError("vocab contains duplicate words")
        self.max_len = max_len
        self.hash_buckets = hash_buckets
        self.vocab = tuple(vocab)
        self._index = {w: i + 2 for i, w in enumerate(self.vocab)}

    @property
    def vocab_size(self) -> int:
        """Number of distinct ids (padding, BOS, vocabulary, hash buckets)."""
        return 2 + len(self.vocab) + self.hash_buckets

    def words(self, text: str) -> list[str]:
        """Split `text` into lower-case words and punctuation marks."""
        return _WORD_RE.findall(text.lower())

    def word_id(self, word: str) -> int:
        """Id of one (lower-case) word: its vocabulary id or its CRC-32 hash bucket."""
        idx = self._index.get(word)
        if idx is not None:
            return idx
        return 2 + len(self.vocab) + zlib.crc32(word.encode("utf-8")) % self.hash_buckets

    def encode(self, text: str) -> tuple[np.ndarray, np.ndarray]:
        """Tokenize one instruction.

        Returns ids (max_len,) int64 (BOS first, PAD after the end) and mask
        (max_len,) bool, True on real tokens. Raises `TokenizerError` on an empty
        instruction (no words after stripping).
        """
        if not isinstance(text, str):
            raise TokenizerError(f"instruction must be a str; got {type(text).__name__}")
        words = self.words(text)
        if not words:
            raise TokenizerError(f"instruction is empty: {text!r}")
        ids = [BOS_ID] + [self.word_id(w) for w in words][: self.max_len - 1]
        out = np.full(self.max_len, PAD_ID, dtype=np.int64)
        out[: len(ids)] = ids
        return out, out != PAD_ID

    def encode_batch(self, texts: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """Tokenize a list: ids (B, max_len) int64, mask (B, max_len) bool."""
        pairs = [self.encode(t) for t in texts]
        return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
