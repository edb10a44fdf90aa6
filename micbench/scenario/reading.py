"""Reading input files: UTF-8 text of a bounded size, and YAML parsed safely and strictly.

:func:`read_yaml` gives the values of ``yaml.safe_load`` and refuses, with a
one-line :class:`~micbench.errors.ScenarioError` naming the line, duplicate
keys, nesting deeper than ``MAX_DEPTH`` and more than ``MAX_VALUES`` values;
every mapping and list it returns is its own object (aliases are copied apart), so
changing one place of the tree never changes another.
"""

from __future__ import annotations

import yaml

from micbench.errors import ScenarioError, shown
from micbench.scenario.fields import MAX_DEPTH, MAX_FILE_BYTES, MAX_VALUES

__all__ = ["read_text_file", "read_yaml", "line_of"]


def read_text_file(path, *, what="file", max_bytes=MAX_FILE_BYTES):
    """The text of a UTF-8 input file, or a one-line :class:`ScenarioError` naming it.

    Refuses a missing or unreadable file, one larger than ``max_bytes``, and
    one that is not UTF-8 text (Latin-1, UTF-16, binary), saying where.
    """
    source = str(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise ScenarioError(f"{what} not found", source=source) from None
    except IsADirectoryError:
        raise ScenarioError(f"is a folder, not a {what}", source=source) from None
    except OSError as exc:
        raise ScenarioError(f"cannot read ({exc.strerror})", source=source) from None
    if len(raw) > max_bytes:
        raise ScenarioError(f"is larger than {max_bytes} bytes; a {what} this large is not one micbench reads", source=source)
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ScenarioError("is UTF-16 text; save it as UTF-8", source=source)
    if b"\x00" in raw:
        raise ScenarioError(f"is a binary file (it holds NUL bytes), not a {what} of text", source=source)
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ScenarioError(f"is not UTF-8 text (byte 0x{raw[exc.start]:02x} at line {line}); save it as UTF-8",
                            source=source) from None


class _DuplicateKey(Exception):
    pass


def _strict_loader():
    """PyYAML's safe loader (libyaml's parser where built: the same values as ``yaml.safe_load``) that refuses duplicate keys."""
    base = yaml.CSafeLoader if getattr(yaml, "__with_libyaml__", False) else yaml.SafeLoader

    class StrictSafeLoader(base):
        def construct_mapping(self, node, deep=False):
            if isinstance(node, yaml.MappingNode):
                first = {}
                for key_node, _ in node.value:
                    if key_node.tag == "tag:yaml.org,2002:merge":  # '<<' merges: later keys override them, as YAML says
                        continue
                    key, mark = self.construct_object(key_node, deep=True), key_node.start_mark
                    try:
                        if key in first:
                            where = (f"line {mark.line + 1}, columns {first[key].column + 1} and {mark.column + 1}"
                                     if first[key].line == mark.line else f"lines {first[key].line + 1} and {mark.line + 1}")
                            raise _DuplicateKey(f"key {shown(key)} is given twice ({where}); keep one", mark.line + 1)
                        first[key] = mark
                    except TypeError:  # an unhashable key: the constructor's own error says so
                        continue
            return super().construct_mapping(node, deep=deep)

    return StrictSafeLoader


_LOADER = None


def read_yaml(text_, *, source, field=None):
    """Parse YAML text strictly and safely: the values of ``yaml.safe_load``, or a one-line :class:`ScenarioError`.

    Beyond ``safe_load`` it refuses duplicate keys in a mapping (naming both
    lines), nesting deeper than ``MAX_DEPTH``, more than ``MAX_VALUES`` values
    (aliases expanded: no "billion laughs") and text longer than
    ``MAX_FILE_BYTES``. Errors name the line: ``source: line 12: ...``.

    An alias (``*name``) becomes a copy of its anchor's value, not the same
    object: an override or a sweep through one place changes that place only.
    """
    global _LOADER
    if _LOADER is None:
        _LOADER = _strict_loader()

    def error(message, line=None):
        where = ", ".join(p for p in (field, f"line {line}" if line else None) if p) or None
        return ScenarioError(message, source=source, field=where)

    if len(text_) > MAX_FILE_BYTES:
        raise error(f"is longer than {MAX_FILE_BYTES} characters")
    def check_depth(loader):
        # from the parser's events (iterative), so the recursive composer never meets a deep tree
        depth = 0
        for event in yaml.parse(text_, Loader=loader):
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                if depth > MAX_DEPTH:
                    raise error(f"is nested deeper than {MAX_DEPTH} levels of mappings and lists", event.start_mark.line + 1)
            elif isinstance(event, yaml.CollectionEndEvent):
                depth -= 1

    try:
        check_depth(_LOADER)
        data = yaml.load(text_, Loader=_LOADER)
    except _DuplicateKey as exc:
        raise error(exc.args[0], exc.args[1]) from None
    except yaml.YAMLError as exc:
        if not isinstance(exc, yaml.constructor.ConstructorError):
            # libyaml's parser errors are terse: the pure-Python parser's (iterative, with the line) say more
            try:
                check_depth(yaml.SafeLoader)
            except yaml.YAMLError as python_exc:
                exc = python_exc
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise error(f"not valid YAML: {problem}", mark.line + 1 if mark else None) from None
    except (ValueError, OverflowError) as exc:  # e.g. an integer of more than 4300 digits
        raise error(f"not valid YAML: {exc}") from None
    except RecursionError:  # (the depth bound above keeps this out of reach; belt and braces)
        raise error(f"is nested deeper than {MAX_DEPTH} levels of mappings and lists") from None
    return _copied_apart(data, error)


def _copied_apart(data, error):
    """``data`` with every mapping and list its own object, counting the values on the way (at most ``MAX_VALUES``).

    PyYAML gives an alias (``*six_dof_arm``) the anchor's own Python object, so an override of one place that shares
    it would change every place. The copy is made node by node, iteratively, and a node's entries are counted before
    they are queued: an alias of an alias ("billion laughs") or of its own ancestor is refused before it takes time
    or memory.
    """
    holder = [None]
    count, stack = 1, [(data, holder, 0)]
    while stack:
        node, parent, key = stack.pop()
        if isinstance(node, (dict, list)):
            count += len(node)
            if count > MAX_VALUES:
                raise error(f"holds more than {MAX_VALUES} values (aliases expanded)")
        if isinstance(node, dict):
            fresh = parent[key] = dict.fromkeys(node)  # (the keys, in order: scalars, never shared mutably)
            stack.extend((value, fresh, k) for k, value in node.items())
        elif isinstance(node, list):
            fresh = parent[key] = [None] * len(node)
            stack.extend((value, fresh, i) for i, value in enumerate(node))
        else:  # a scalar (or a !!set of them)
            parent[key] = node
    return holder[0]


def line_of(text, field_path):
    """The 1-based line of ``field_path`` (``"a.b.0.c"``) in a YAML document, or of its deepest existing parent."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return None
    line = None
    for part in str(field_path).split("."):
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                if key.value == part:
                    line, node = key.start_mark.line + 1, value
                    break
            else:
                return line
        elif isinstance(node, yaml.SequenceNode) and part.lstrip("-").isdigit() and -len(node.value) <= int(part) < len(node.value):
            node = node.value[int(part)]
            line = node.start_mark.line + 1
        else:
            return line
    return line
