"""DA tables through Hugging Face `datasets`: reading a CSV / Parquet / JSON table, and the
tokenised splits of `train-da`, cached by fingerprint.

`read_text_table` reads a table with `datasets.load_dataset` (builder "csv", "parquet" or
"json" by the file's suffix; every CSV column as text, empty cells missing; JSON as records or
JSON Lines). A Parquet file's page checksums and corpus-tools content hash are verified first
(`tables.read_table`). Any failure is one InputError naming the file.

`tokenise` gives a prepared split (text, label[, context]) a `ClassLabel` label feature and
its token ids by `Dataset.map`. The map's fingerprint combines the split's content
(`tables.content_sha256`), the label names, the tokenizer (its tokenizer.json state, normaliser
included) and the maximum length; the result is stored as `tokens-<fingerprint>.arrow` in
`cache_dir() / TOKENS_DIR`, so a second `train-da` run on the same table and settings reads the
tokens back instead of tokenising (its log says so).

Cache: `cache_dir()` is the `datasets` cache, `HF_DATASETS_CACHE` (default
`~/.cache/huggingface/datasets`): `load_dataset`'s Arrow copies of the tables read (keyed by
path and modification time) and the tokenised splits. It is never inside a model folder, holds
nothing a model needs, and may be deleted at any time (the next run rebuilds what it needs).
"""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import datasets
import pandas as pd
from datasets.fingerprint import Hasher
from transformers import PreTrainedTokenizerBase

from corpus_tools.core import tables
from corpus_tools.core.errors import InputError

log = logging.getLogger(__name__)

#: `load_dataset` builder of each accepted table suffix.
BUILDERS = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet", ".json": "json", ".jsonl": "json"}
#: CSV cells as `pandas.read_csv(dtype=str, keep_default_na=False, na_values=[""])` reads them.
CSV_OPTIONS = {"keep_default_na": False, "na_values": [""]}
#: Folder of the tokenised splits inside `cache_dir()`.
TOKENS_DIR = Path("corpus_tools") / "train_da"


def cache_dir() -> Path:
    """The `datasets` cache folder (`HF_DATASETS_CACHE`), as read when `datasets` was imported."""
    return Path(datasets.config.HF_DATASETS_CACHE)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """No `datasets` progress bars (a refused table stays one line on stderr); restored afterwards."""
    was_disabled = datasets.utils.are_progress_bars_disabled()
    datasets.disable_progress_bars()
    try:
        yield
    finally:
        if not was_disabled:
            datasets.enable_progress_bars()


def read_text_table(path: str | Path) -> pd.DataFrame:
    """A CSV (.csv), Parquet (.parquet/.pq) or JSON (.json/.jsonl) table read by `datasets.load_dataset`."""
    path = Path(path)
    builder = BUILDERS.get(path.suffix.lower())
    if not path.is_file():
        raise InputError(path, "table not found")
    if builder is None:
        raise InputError(path, f"not a Parquet, CSV or JSON table (suffix {path.suffix or 'missing'})")
    options: dict[str, Any] = {}
    try:   # datasets refuses a table without rows: such a table is returned as read here
        if builder == "parquet":
            table = tables.read_table(path)  # page checksums and the content hash, which datasets does not check
            if table.num_rows == 0:
                return table.to_pandas()
        elif builder == "csv":
            head = pd.read_csv(path, nrows=1, dtype=str)
            if head.empty:
                return head
            options = {**CSV_OPTIONS,
                       "features": datasets.Features({c: datasets.Value("string") for c in head.columns})}
        with _quiet():
            data = datasets.load_dataset(builder, data_files=str(path), split="train", cache_dir=str(cache_dir()),
                                         **options)
        return data.to_pandas()
    except InputError as exc:
        raise InputError(path, f"unreadable {builder} table: {exc.reason}") from None
    except Exception as exc:  # pandas, pyarrow and datasets raise many types for a corrupt file
        raise InputError(path, f"unreadable {builder} table ({exc.__class__.__name__})") from None


def _tokenizer_state(tokenizer: PreTrainedTokenizerBase) -> str:
    """tokenizer.json of `tokenizer` without the truncation and padding its last call left behind."""
    state = json.loads(tokenizer.backend_tokenizer.to_str())
    state.pop("truncation", None)
    state.pop("padding", None)
    return json.dumps(state, sort_keys=True)


def _encode(batch: dict[str, list], tokenizer: PreTrainedTokenizerBase, max_length: int) -> dict[str, list]:
    """Token ids of a batch: the text, with the context as second segment when there is one."""
    return {"input_ids": tokenizer(batch["text"], batch.get("context"), truncation=True,
                                   max_length=max_length)["input_ids"]}


def tokenise(df: pd.DataFrame, tokenizer: PreTrainedTokenizerBase, labels: Sequence[str], max_length: int,
             name: str = "rows") -> datasets.Dataset:
    """Columns `input_ids` and `label` (a ClassLabel over `labels`, in that order) of `df`'s rows.

    Tokenised by `Dataset.map` into `cache_dir() / TOKENS_DIR`, or read from there when the same
    rows, labels, tokenizer and `max_length` were tokenised before; `name` (e.g. "train") is for the log.
    """
    columns = [c for c in ("text", "context") if c in df.columns]
    features = datasets.Features({c: datasets.Value("string") for c in [*columns, "label"]})
    with _quiet():
        data = datasets.Dataset.from_pandas(df[[*columns, "label"]], features=features, preserve_index=False)
        data = data.cast_column("label", datasets.ClassLabel(names=list(labels)))
        fingerprint = Hasher.hash([tables.content_sha256(data.data.table), list(labels),
                                   _tokenizer_state(tokenizer), max_length])
        path = cache_dir() / TOKENS_DIR / f"tokens-{fingerprint}.arrow"
        cached = path.is_file()
        path.parent.mkdir(parents=True, exist_ok=True)
        out = data.map(_encode, batched=True, fn_kwargs={"tokenizer": tokenizer, "max_length": max_length},
                       remove_columns=columns, cache_file_name=str(path), new_fingerprint=fingerprint,
                       load_from_cache_file=True)
    if cached:
        log.info("%s split: tokens of %d rows read from the cache (%s): tokenisation skipped", name, len(out), path)
    else:
        log.info("%s split: tokenised %d rows, cached as %s", name, len(out), path)
    return out
