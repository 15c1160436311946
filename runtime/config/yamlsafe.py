"""The configuration reader that a hostile file cannot hang, crash or flood.

A configuration file is read by :func:`read_config_mapping` and nothing else.
Every way a file can go wrong ends in one :class:`ConfigFileError` whose text
is one line, ``FILE:LINE:COL: KEY.PATH: problem`` (location and key path where
there is one), which the command line prints and turns into exit code 2.

What is refused, and why it is refused *before* the cost is paid:

* anything but a regular file (a FIFO would block the open, ``/dev/zero``
  never ends, a directory is a mistake): ``os.stat`` first, then an
  ``O_NONBLOCK`` open and ``fstat`` again on the descriptor, which must be
  the same file;
* more than ``max_bytes`` (1 MiB): at most ``max_bytes + 1`` bytes are read;
* text that is not UTF-8 (strict decoding; the error gives the byte offset).
  A UTF-8 byte-order mark at the start is accepted and dropped (editors on
  Windows write one); a UTF-16/32 one is refused with its own message;
* nesting deeper than ``max_depth`` (32) levels, counted while composing, so
  neither PyYAML nor :func:`runtime.config.schema.build` ever recurses deeply;
* duplicate keys (YAML says a key is unique; PyYAML silently keeps the last),
  with the line of the first occurrence; keys must be scalars;
* aliases beyond ``max_aliases`` (100), aliases to the node that contains them
  (recursive structures), and documents whose size *with aliases expanded* is
  over ``max_nodes`` (20 000; the shipped configurations have 110 to 150): a
  "billion laughs" file is refused after composing its first few kilobytes,
  and no expanded value is ever printed;
* merge keys (``<<: *base``): refused with a pointer to ``extends:``, which is
  this project's way to share settings (their override rules and a merge of
  merges are not worth the surprises);
* numbers spelled with more than 100 characters (Python's int of a long
  base-60 literal ``1:2:3:…`` is quadratic);
* an empty file (or a null document): "empty configuration"; a top level that
  is not a mapping.

Overlays
--------
A top-level ``extends:`` names one file or a list of files, each relative to
the file that names it (or absolute).  The bases are read (recursively, with
the same limits), merged left to right, and the file itself is merged on top:
mappings merge key by key, recursively; any other value (scalar, list, null)
replaces.  ``extends`` chains are at most ``max_extends`` (8) deep, at most
:data:`MAX_FILES` files are read for one configuration, and a cycle is refused
with the chain that closes it.  Relative paths *inside* values (such as
``layout.frames_path``) are not rewritten: they resolve beside the top file
given to ``--config`` (and then ``configs/``), as without overlays.

:func:`apply_sets` applies ``--set KEY=VALUE`` items (dotted key paths, values
parsed by the same safe loader, so ``60`` is an int and ``[0, 1]`` a list).
Keys are not checked here: :func:`runtime.config.schema.build` refuses unknown
ones with a did-you-mean and the full dotted key path.
"""
from __future__ import annotations

import os
import stat
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.events import AliasEvent, MappingEndEvent, SequenceEndEvent
from yaml.nodes import MappingNode, ScalarNode, SequenceNode
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import Resolver
from yaml.scanner import Scanner

from runtime.errors import ConfigError

try:  # libyaml scans and parses; composing stays in Python, where the limits live.
    from yaml._yaml import CParser
except ImportError:  # PyYAML built without libyaml: the pure-Python parser, same limits
    CParser = None

MAX_BYTES = 1 << 20
MAX_DEPTH = 32
MAX_NODES = 20_000
MAX_ALIASES = 100
MAX_EXTENDS = 8
MAX_FILES = 32
SET_MAX_BYTES = 64 << 10
MAX_NUMBER_CHARS = 100
EXCERPT_CHARS = 60
_MESSAGE_CHARS = 240
_PATH_CHARS = 200
_MERGE_TAG = "tag:yaml.org,2002:merge"


class ConfigFileError(ConfigError):
    """A configuration file (or ``--set`` item) that cannot be read as a mapping.

    ``where`` is ``FILE``, ``FILE:LINE:COL`` or ``--set ITEM``; the text is
    ``where: key.path: message`` on one line.
    """

    def __init__(self, where: str, key_path: str, message: str):
        message = _one_line(message, _MESSAGE_CHARS)
        super().__init__(key_path, message)
        self.where = where
        text = f"{key_path}: {message}" if key_path else message
        self.args = (f"{where}: {text}" if where else text,)


@dataclass(frozen=True)
class Limits:
    max_bytes: int = MAX_BYTES
    max_depth: int = MAX_DEPTH
    max_nodes: int = MAX_NODES
    max_aliases: int = MAX_ALIASES


# --------------------------------------------------------------------------------------
# Short texts: messages carry excerpts, never whole values


def _one_line(text: str, limit: int) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


def excerpt(value: Any, limit: int = EXCERPT_CHARS) -> str:
    """``repr`` of a scalar (or a string) cut to ``limit`` characters."""
    if isinstance(value, (str, bytes)) and len(value) > limit:
        value = value[:limit]
        return repr(value)[: limit - 1] + "…"
    try:
        text = repr(value)
    except ValueError:  # an int beyond Python's digit limit
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _key_text(key: Any) -> str:
    if isinstance(key, str) and key and len(key) <= 40 and key.replace("_", "a").replace("-", "a").isalnum():
        return key
    return excerpt(key, 40)


def format_path(parts: Iterable[str]) -> str:
    """``a.b[2].c`` from components (keys already through :func:`_key_text`, indexes as ``[i]``)."""
    text = ""
    for p in parts:
        text += p if (p.startswith("[") or not text) else "." + p
    if len(text) > _PATH_CHARS:
        text = text[: _PATH_CHARS // 2 - 1] + "…" + text[-(_PATH_CHARS // 2):]
    return text


def _where(name: str, mark: Any) -> str:
    if mark is None:
        return name
    return f"{name}:{mark.line + 1}:{mark.column + 1}"


# --------------------------------------------------------------------------------------
# The loader: counts while composing, refuses before constructing


class _Refused(Exception):
    def __init__(self, mark: Any, key_path: str, message: str):
        super().__init__(message)
        self.mark, self.key_path, self.message = mark, key_path, message


class _BoundedComposer(Composer):
    """PyYAML's composer with depth, size, alias and key checks on the way."""

    def _init_limits(self, limits: Limits, base_path: list[str]) -> None:
        self._limits = limits
        # A --set value is composed where its key puts it: depth and key path start there.
        self._depth = len(base_path)
        self._path: list[str] = list(base_path)
        self._size: dict[int, tuple[int, int]] = {}  # id(node) -> (expanded nodes, height)
        self._aliases = 0
        self._composed = 0

    def _refuse(self, mark: Any, message: str, path: list[str] | None = None) -> None:
        raise _Refused(mark, format_path(self._path if path is None else path), message)

    def compose_node(self, parent, index):
        lim = self._limits
        if self.check_event(AliasEvent):
            event = self.peek_event()
            self._aliases += 1
            if self._aliases > lim.max_aliases:
                self._refuse(event.start_mark, f"more than {lim.max_aliases} aliases (*name) in one file")
            node = super().compose_node(parent, index)
            size = self._size.get(id(node))
            if size is None:
                self._refuse(event.start_mark, f"alias *{_one_line(event.anchor, 40)} is inside the node "
                             "it refers to (a recursive structure)")
            if self._depth + size[1] > lim.max_depth:
                self._refuse(event.start_mark, f"nested deeper than {lim.max_depth} levels (through an alias)")
            return node
        event = self.peek_event()
        self._composed += 1
        if self._composed > lim.max_nodes:
            self._refuse(event.start_mark, f"more than {lim.max_nodes} values in one file")
        self._depth += 1
        if self._depth > lim.max_depth:
            self._refuse(event.start_mark, f"nested deeper than {lim.max_depth} levels")
        node = super().compose_node(parent, index)
        self._depth -= 1
        if isinstance(node, ScalarNode):
            weight, height = 1, 1
        else:
            children = node.value if isinstance(node, SequenceNode) else [n for kv in node.value for n in kv]
            weight = 1 + sum(self._size[id(c)][0] for c in children)
            height = 1 + max((self._size[id(c)][1] for c in children), default=0)
            if weight > lim.max_nodes:
                self._refuse(node.start_mark, f"expands to more than {lim.max_nodes} values with its "
                             "aliases (a 'billion laughs' structure?)")
        self._size[id(node)] = (weight, height)
        return node

    def compose_sequence_node(self, anchor):
        start_event = self.get_event()
        tag = start_event.tag
        if tag is None or tag == "!":
            tag = self.resolve(SequenceNode, None, start_event.implicit)
        node = SequenceNode(tag, [], start_event.start_mark, None, flow_style=start_event.flow_style)
        if anchor is not None:
            self.anchors[anchor] = node
        index = 0
        while not self.check_event(SequenceEndEvent):
            self._path.append(f"[{index}]")
            node.value.append(self.compose_node(node, index))
            self._path.pop()
            index += 1
        node.end_mark = self.get_event().end_mark
        return node

    def compose_mapping_node(self, anchor):
        start_event = self.get_event()
        tag = start_event.tag
        if tag is None or tag == "!":
            tag = self.resolve(MappingNode, None, start_event.implicit)
        node = MappingNode(tag, [], start_event.start_mark, None, flow_style=start_event.flow_style)
        if anchor is not None:
            self.anchors[anchor] = node
        first_line: dict[Any, int] = {}
        while not self.check_event(MappingEndEvent):
            key_event = self.peek_event()
            item_key = self.compose_node(node, None)
            if not isinstance(item_key, ScalarNode):
                self._refuse(key_event.start_mark, "a key must be a plain value, not a list or a mapping")
            if item_key.tag == _MERGE_TAG:
                self._refuse(key_event.start_mark, "merge keys (<<) are not supported; "
                             "use extends: OTHER.yaml at the top of the file")
            key = self.construct_object(item_key)
            try:
                seen = key in first_line
            except TypeError:
                self._refuse(key_event.start_mark, f"key {excerpt(key)} cannot be a mapping key")
            part = _key_text(key)
            if seen:
                self._refuse(key_event.start_mark, f"duplicate key (first at line {first_line[key]})",
                             self._path + [part])
            first_line[key] = key_event.start_mark.line + 1
            self._path.append(part)
            item_value = self.compose_node(node, item_key)
            self._path.pop()
            node.value.append((item_key, item_value))
        node.end_mark = self.get_event().end_mark
        return node


class _BoundedConstructor(SafeConstructor):
    def _number_text(self, node) -> str:
        value = self.construct_scalar(node)
        if len(value) > MAX_NUMBER_CHARS:
            raise _Refused(node.start_mark, "", f"a number of {len(value)} characters "
                           f"(at most {MAX_NUMBER_CHARS}): {excerpt(value, 30)}")
        return value

    def construct_yaml_int(self, node):
        self._number_text(node)
        return super().construct_yaml_int(node)

    def construct_yaml_float(self, node):
        self._number_text(node)
        return super().construct_yaml_float(node)


_BoundedConstructor.add_constructor("tag:yaml.org,2002:int", _BoundedConstructor.construct_yaml_int)
_BoundedConstructor.add_constructor("tag:yaml.org,2002:float", _BoundedConstructor.construct_yaml_float)


class _PyLoader(Reader, Scanner, Parser, _BoundedComposer, _BoundedConstructor, Resolver):
    c_parser = False

    def __init__(self, text: str, limits: Limits, base_path: list[str]):
        Reader.__init__(self, text)
        Scanner.__init__(self)
        Parser.__init__(self)
        Composer.__init__(self)
        _BoundedConstructor.__init__(self)
        Resolver.__init__(self)
        self._init_limits(limits, base_path)


if CParser is not None:
    class _CLoader(_BoundedComposer, CParser, _BoundedConstructor, Resolver):
        c_parser = True

        def __init__(self, text: str, limits: Limits, base_path: list[str]):
            CParser.__init__(self, text)
            Composer.__init__(self)
            _BoundedConstructor.__init__(self)
            Resolver.__init__(self)
            self._init_limits(limits, base_path)

    _Loader: type = _CLoader
else:  # pragma: no cover - depends on how PyYAML was built
    _CLoader = None
    _Loader = _PyLoader
LOADERS = tuple(cls for cls in (_CLoader, _PyLoader) if cls is not None)


_EMPTY = object()


def _offset_to_line_col(data: bytes, offset: int) -> tuple[int, int]:
    offset = max(0, min(offset, len(data)))
    line = data.count(b"\n", 0, offset) + 1
    return line, offset - (data.rfind(b"\n", 0, offset) + 1) + 1


def _yaml_error(exc: yaml.YAMLError, name: str, text: str, c_parser: bool) -> ConfigFileError:
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        problem = exc.problem or exc.context or "not valid YAML"
        if exc.problem and exc.context:
            at = f" at line {exc.context_mark.line + 1}" if exc.context_mark is not None else ""
            problem = f"{problem} ({exc.context}{at})"
        return ConfigFileError(_where(name, mark), "", problem)
    if isinstance(exc, yaml.reader.ReaderError):
        # The C reader counts bytes of the UTF-8 text, the Python one characters.
        offset = exc.position if c_parser else len(text[: exc.position].encode())
        line, col = _offset_to_line_col(text.encode(), offset)
        char = exc.character
        what = f"#x{char:04x}" if isinstance(char, int) else excerpt(char, 12)
        return ConfigFileError(f"{name}:{line}:{col}", "", f"character {what} is not allowed in YAML: {exc.reason}")
    return ConfigFileError(name, "", f"not valid YAML: {exc}")


def parse_text(text: str, name: str, limits: Limits = Limits(), *, base_path: Iterable[str] = (),
               loader: type | None = None) -> Any:
    """One YAML document of ``text`` under ``limits``; :data:`_EMPTY` for no document at all.

    ``base_path``: the key path the document will sit under (a ``--set``
    value), for the depth limit and for the key paths in messages.
    ``loader``: one of :data:`LOADERS` (default: libyaml's parser if PyYAML has it).
    """
    loader_cls = loader or _Loader
    loader = None
    try:
        # The pure-Python reader checks every character when it is made.
        loader = loader_cls(text, limits, [_key_text(p) for p in base_path])
        node = loader.get_single_node()
        if node is None:
            return _EMPTY
        return loader.construct_document(node)
    except _Refused as exc:
        raise ConfigFileError(_where(name, exc.mark), exc.key_path, exc.message) from None
    except yaml.YAMLError as exc:
        raise _yaml_error(exc, name, text, loader_cls.c_parser) from None
    except RecursionError:  # cannot happen under max_depth; a traceback must not either
        raise ConfigFileError(name, "", "nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()


# --------------------------------------------------------------------------------------
# Reading one file


def _kind(mode: int) -> str:
    for test, kind in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return kind
    return "not a regular file"


def read_bytes(path: str | Path, max_bytes: int = MAX_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``; refuses anything else unopened."""
    name = str(path)
    try:
        st = os.stat(path)
    except (OSError, ValueError) as exc:
        raise ConfigFileError(name, "", f"cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigFileError(name, "", f"is {_kind(st.st_mode)}; a configuration must be a regular file")
    if st.st_size > max_bytes:
        raise ConfigFileError(name, "", f"{st.st_size} bytes, over the limit of {max_bytes} bytes")
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise ConfigFileError(name, "", f"cannot read: {exc.strerror}") from None
    try:
        st2 = os.fstat(fd)
        if not stat.S_ISREG(st2.st_mode) or (st2.st_dev, st2.st_ino) != (st.st_dev, st.st_ino):
            raise ConfigFileError(name, "", "was replaced while being opened; a configuration must be a regular file")
        chunks, remaining = [], max_bytes + 1
        while remaining > 0:
            chunk = os.read(fd, min(remaining, 1 << 16))
            if not chunk:
                break
            chunks.append(chunk)
            remaining -= len(chunk)
    except OSError as exc:
        raise ConfigFileError(name, "", f"cannot read: {exc.strerror}") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > max_bytes:
        raise ConfigFileError(name, "", f"over the limit of {max_bytes} bytes")
    return data


def decode_utf8(data: bytes, name: str) -> str:
    """Strict UTF-8 (a leading UTF-8 byte-order mark dropped); errors give the byte offset."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    elif data[:4] in (b"\xff\xfe\x00\x00", b"\x00\x00\xfe\xff"):
        raise ConfigFileError(f"{name}:1:1", "", "UTF-32 text (byte-order mark); save the file as UTF-8")
    elif data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise ConfigFileError(f"{name}:1:1", "", "UTF-16 text (byte-order mark); save the file as UTF-8")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line, col = _offset_to_line_col(data, exc.start)
        raise ConfigFileError(f"{name}:{line}:{col}", "", f"not UTF-8: byte {data[exc.start]:#04x} "
                              f"at byte offset {exc.start} ({exc.reason})") from None


def _read_one(path: Path, limits: Limits) -> dict:
    name = str(path)
    text = decode_utf8(read_bytes(path, limits.max_bytes), name)
    data = parse_text(text, name, limits)
    if data is _EMPTY or data is None:
        raise ConfigFileError(name, "", "empty configuration (expected a mapping of sections)")
    if not isinstance(data, dict):
        raise ConfigFileError(name, "", f"the top level must be a mapping (key: value), got {_type_name(data)}")
    return data


def _type_name(value: Any) -> str:
    """``a list``, ``an integer``: what a value is, with its article."""
    return {list: "a list", dict: "a mapping", str: "a string", bool: "a boolean", int: "an integer",
            float: "a number", type(None): "null"}.get(type(value), f"a {type(value).__name__}")


def _chain_text(names: list[str]) -> str:
    if len(names) > 5:
        names = names[:1] + [f"… ({len(names) - 3} more)"] + names[-2:]
    return " -> ".join(names)


# --------------------------------------------------------------------------------------
# Overlays


def deep_merge(base: Mapping, over: Mapping) -> dict:
    """``over`` on top of ``base``: mappings merge key by key, anything else replaces (new dicts only)."""
    out = dict(base)
    for key, value in over.items():
        old = out.get(key)
        out[key] = deep_merge(old, value) if isinstance(old, dict) and isinstance(value, dict) else value
    return out


def count_values(obj: Any, limit: int) -> int:
    """Nodes in ``obj`` (shared references counted each time), stopping just above ``limit``."""
    count, stack = 0, [obj]
    while stack and count <= limit:
        item = stack.pop()
        count += 1
        if isinstance(item, dict):
            stack.extend(item.keys())
            stack.extend(item.values())
        elif isinstance(item, (list, tuple)):
            stack.extend(item)
    return count


def read_config_mapping(path: str | Path, *, max_bytes: int = MAX_BYTES, max_depth: int = MAX_DEPTH,
                        max_nodes: int = MAX_NODES, max_aliases: int = MAX_ALIASES,
                        max_extends: int = MAX_EXTENDS) -> dict:
    """Read a configuration file and its ``extends:`` bases into one plain mapping; see the module doc."""
    limits = Limits(max_bytes, max_depth, max_nodes, max_aliases)
    files = [0]
    data = _read_with_bases(Path(path), (), limits, max_extends, files)
    if files[0] > 1 and count_values(data, max_nodes) > max_nodes:
        raise ConfigFileError(str(path), "extends", f"the merged configuration has more than {max_nodes} values")
    return data


def _read_with_bases(path: Path, chain: tuple, limits: Limits, max_extends: int, files: list) -> dict:
    display = os.path.normpath(path)
    real = os.path.realpath(path)
    chain_names = [name for name, _ in chain]
    if real in (r for _, r in chain):
        raise ConfigFileError(chain_names[-1], "extends", "cycle: " + _chain_text(chain_names + [display]))
    if len(chain) > max_extends:
        raise ConfigFileError(chain_names[-1], "extends", f"more than {max_extends} levels of extends: "
                              + _chain_text(chain_names + [display]))
    files[0] += 1
    if files[0] > MAX_FILES:
        raise ConfigFileError(chain_names[-1], "extends", f"more than {MAX_FILES} files in one configuration")
    data = _read_one(path, limits)
    bases = data.pop("extends", _EMPTY)
    if bases is _EMPTY:
        return data
    if isinstance(bases, str):
        bases = [bases]
    if not isinstance(bases, list) or not bases:
        raise ConfigFileError(display, "extends", f"expected a file name or a list of file names, "
                              f"got {_type_name(bases)}")
    if len(bases) > MAX_FILES:
        raise ConfigFileError(display, "extends", f"{len(bases)} files; at most {MAX_FILES} in one configuration")
    for i, base in enumerate(bases):
        if not isinstance(base, str) or not base.strip():
            raise ConfigFileError(display, f"extends[{i}]" if len(bases) > 1 else "extends",
                                  f"expected a file name, got {excerpt(base)}")
    chain = chain + ((display, real),)
    merged: dict = {}
    for base in bases:
        base_path = Path(base).expanduser()
        if not base_path.is_absolute():
            base_path = path.parent / base_path
        try:
            os.stat(base_path)
        except (OSError, ValueError) as exc:
            raise ConfigFileError(display, "extends", f"cannot read {os.path.normpath(base_path)}: "
                                  f"{getattr(exc, 'strerror', None) or exc}") from None
        merged = deep_merge(merged, _read_with_bases(base_path, chain, limits, max_extends, files))
    return deep_merge(merged, data)


# --------------------------------------------------------------------------------------
# --set KEY=VALUE


def parse_set(item: str, limits: Limits = Limits(max_bytes=SET_MAX_BYTES)) -> tuple[list[str], Any]:
    """``"a.b.c=VALUE"`` as (``["a", "b", "c"]``, YAML value of VALUE)."""
    where = f"--set {excerpt(item)}"
    if not isinstance(item, str):
        raise ConfigFileError(where, "", "expected KEY=VALUE")
    if "=" not in item:
        raise ConfigFileError(where, "", "missing '=': use --set KEY=VALUE (for example plant.mass_kg=60)")
    key, value_text = item.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigFileError(where, "", "empty key: use --set KEY=VALUE")
    parts = key.split(".")
    if any(not p.strip() or p != p.strip() for p in parts):
        raise ConfigFileError(where, "", f"empty or padded component in key {excerpt(key)}")
    if len(parts) >= limits.max_depth:
        raise ConfigFileError(where, "", f"key deeper than {limits.max_depth - 1} levels")
    if parts[0] == "extends":
        raise ConfigFileError(where, "extends", "cannot be set from the command line; write it in the file")
    if len(value_text.encode("utf-8", "surrogatepass")) > limits.max_bytes:
        raise ConfigFileError(where, format_path(_key_text(p) for p in parts),
                              f"value over the limit of {limits.max_bytes} bytes")
    if "\x00" in value_text:
        raise ConfigFileError(where, format_path(_key_text(p) for p in parts), "NUL character in the value")
    value = parse_text(value_text, f"--set {excerpt(key)}", limits, base_path=parts)
    return parts, (None if value is _EMPTY else value)


def apply_sets(mapping: Mapping, sets: Iterable[str] = ()) -> dict:
    """``mapping`` with each ``KEY=VALUE`` of ``sets`` applied in order (a new dict; the input is not changed).

    Missing intermediate sections are created; a null section counts as empty
    (as in :func:`runtime.config.schema.build`); setting inside anything else
    (a number, a list) is refused with the key path.
    """
    result = dict(mapping)
    for item in sets:
        parts, value = parse_set(item)
        try:
            result = set_in(result, parts, value)
        except NotASection as exc:
            inside = format_path(_key_text(p) for p in parts[: exc.depth + 1])
            raise ConfigFileError(f"--set {excerpt(item)}", format_path(_key_text(p) for p in parts),
                                  f"cannot set inside {inside}: it is {_type_name(exc.found)}, not a mapping") from None
    return result


class NotASection(ValueError):
    """:func:`set_in` was asked to set inside ``found``, the value at ``parts[depth]``."""

    def __init__(self, depth: int, found: Any):
        super().__init__(f"part {depth} of the path holds a {type(found).__name__}, not a mapping")
        self.depth = depth
        self.found = found


def set_in(mapping: Mapping, parts: Sequence[str], value: Any) -> dict:
    """``mapping`` with the value at the key path ``parts`` set (new dicts along the path).

    Missing or null sections on the way are created; :class:`NotASection` when
    one of them is something else.  The callers (``--set``, sweeps) word the error.
    A mapping set on a section merges into it key by key, as an overlay does
    (:func:`deep_merge`): ``plant={mass_kg: 50}`` changes the mass, and keeps the
    rest of the file's plant rather than putting the schema's defaults in its place.
    """
    out = dict(mapping)
    node = out
    for i, head in enumerate(parts[:-1]):
        child = node.get(head)
        if child is None:
            child = {}
        elif not isinstance(child, dict):
            raise NotASection(i, child)
        child = dict(child)
        node[head] = child
        node = child
    old = node.get(parts[-1])
    node[parts[-1]] = deep_merge(old, value) if isinstance(old, dict) and isinstance(value, dict) else value
    return out


__all__ = [
    "ConfigFileError", "Limits", "MAX_BYTES", "MAX_DEPTH", "MAX_NODES", "MAX_ALIASES", "MAX_EXTENDS", "MAX_FILES",
    "NotASection", "apply_sets", "count_values", "decode_utf8", "deep_merge", "excerpt", "format_path", "parse_set", "parse_text",
    "read_bytes", "read_config_mapping", "set_in",
]
