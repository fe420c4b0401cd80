"""The cache's one key recipe: a stage's result is stored under the hash of what it reads.

:func:`stage_key` is the only place a cache key is made: the stage's name, its declared
inputs (file content hashes, the registry entry, the settings the stage is given) and the
package's code (:func:`code_hash`), as canonical JSON, SHA-256, 16 hex digits. A stage that
is given only the settings it reads (the bench recordings get :func:`eits.compare`'s
``bench_params``) cannot be keyed by a setting it does not read, nor miss one it does.
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path

from eits import __version__


@functools.lru_cache(maxsize=4)
def code_hash(root: Path | None = None) -> str:
    """SHA-256 (16 hex digits) of the package's source files and page templates (``root``:
    the package folder) and version: any code change is a new key."""
    root = Path(root) if root else Path(__file__).resolve().parent
    h = hashlib.sha256(__version__.encode())
    for f in sorted([*root.rglob("*.py"), *root.rglob("*.j2")]):  # code and templates
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def stage_key(stage: str, **inputs) -> str:
    """The key of ``stage``'s result for these ``inputs`` and this code (module docstring);
    values that JSON cannot hold are written as ``str``."""
    blob = {"stage": stage, "code": code_hash(), "inputs": inputs}
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()
                          ).hexdigest()[:16]
