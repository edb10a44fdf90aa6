"""The fingerprint of the Python code the compiled engine mirrors: its syntax tree, without docstrings or comments.

``setup.py`` builds the fingerprints of ``MIRRORED_SOURCES`` into the
engine; :func:`micbench.engine.compiled.stale_sources` compares them with
the files as they are now. Hashing the syntax tree, not the bytes, means an
edited comment or docstring (or a reformatting) leaves the engine usable,
while any change to what the code does refuses it until a rebuild. This
module needs the standard library only: ``setup.py`` loads it by path.
"""

from __future__ import annotations

import ast
import hashlib

__all__ = ["code_fingerprint", "bytes_digest"]


def _strip_docstrings(tree):
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
    return tree


def code_fingerprint(source: bytes | str) -> str:
    """The first 16 hex digits of the SHA-256 of ``source``'s syntax tree with its docstrings removed.

    Comments, docstrings, blank lines and formatting do not change it; any
    change to a statement, a name or a constant does. Source that does not
    parse hashes as its bytes (it cannot be the mirrored code anyway).
    """
    if isinstance(source, str):
        source = source.encode()
    try:
        tree = _strip_docstrings(ast.parse(source))
    except SyntaxError:
        return hashlib.sha256(source).hexdigest()[:16]
    return hashlib.sha256(ast.dump(tree, annotate_fields=True, include_attributes=False).encode()).hexdigest()[:16]


def bytes_digest(source: bytes) -> str:
    """The first 16 hex digits of the SHA-256 of ``source``'s bytes: recorded beside :func:`code_fingerprint` so that
    an unchanged file is recognised without parsing it (13 parses took about 0.1 s of every command's start)."""
    return hashlib.sha256(source).hexdigest()[:16]
