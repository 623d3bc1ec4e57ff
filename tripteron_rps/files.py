"""Bounded reading of the user's files: every trajectory, parameter and mechanism file.

Each file is opened once, checked to be a regular file (a folder, FIFO, device or socket is
named as such, and nothing blocks), read up to a size limit, decoded as UTF-8 (a leading BOM is
dropped, CRLF line ends are accepted) and, for YAML, parsed without aliases and with a nesting
limit, so that no input can make the reader run for ever or allocate more than its size.
"""

from __future__ import annotations

import codecs
import errno
import os
import re
import stat

import yaml

from .errors import InputError

MAX_TEXT_BYTES = 1 << 20  # [bytes] a TOML or YAML file (the shipped ones are ~4 kB)
MAX_CSV_BYTES = 512 << 20  # [bytes] a CSV of samples (solve's output of 200,000 samples: ~300 MB)
MAX_LINE_CHARS = 1 << 20  # [characters] one line of a CSV
MAX_YAML_DEPTH = 32  # nested YAML mappings / sequences
_BOM = codecs.BOM_UTF8
_CHUNK = 1 << 20  # [bytes] read size


def _kind(mode):
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def open_regular(path, limit):
    """Open `path` for reading in binary if it is a regular file of at most `limit` bytes.

    Args:
        path: the file.
        limit: size limit [bytes].

    Returns:
        A binary file object (the caller closes it).

    Raises:
        InputError: missing, unreadable, not a regular file (named), or larger than `limit`.
    """
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer; it is refused below
        fd = os.open(os.fspath(path), os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputError("no such file", file=path) from None
    except (TypeError, ValueError) as exc:  # e.g. an embedded NUL character in the name
        raise InputError(f"invalid file name: {exc}", file=path) from None
    except OSError as exc:
        if exc.errno == errno.ENOTDIR:
            raise InputError("no such file (a part of the path is not a directory)",
                             file=path) from None
        raise InputError(f"cannot read: {exc.strerror or exc}", file=path) from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise InputError(f"is {_kind(info.st_mode)}, not a regular file", file=path)
        if info.st_size > limit:
            raise InputError(f"is {info.st_size} bytes, more than the limit of {limit} bytes",
                             file=path)
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _not_utf8(path, data, start, offset=0, line=1):
    """The error for an invalid byte at `start` of `data` (which begins at `offset`, `line`)."""
    line += data.count(b"\n", 0, start)
    return InputError(f"not UTF-8 text: invalid byte 0x{data[start]:02x} at byte offset "
                      f"{offset + start}", file=path, line=line)


def read_text(path, limit=MAX_TEXT_BYTES):
    """The text of a small file (TOML, YAML, URDF), bounded and decoded.

    Args:
        path: the file.
        limit: size limit [bytes].

    Returns:
        str, without a leading BOM; line ends as in the file (LF or CRLF).

    Raises:
        InputError: as `open_regular`, or the file is not UTF-8 (byte offset and line named).
    """
    with open_regular(path, limit) as f:
        try:
            data = f.read(limit + 1)
        except OSError as exc:
            raise InputError(f"cannot read: {exc.strerror or exc}", file=path) from None
    if len(data) > limit:  # the file grew after it was opened
        raise InputError(f"is more than the limit of {limit} bytes", file=path)
    start = len(_BOM) if data.startswith(_BOM) else 0
    try:
        return data[start:].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _not_utf8(path, data, start + exc.start) from None


def iter_lines(path, limit=MAX_CSV_BYTES, max_line=MAX_LINE_CHARS):
    """The lines of a large text file (a CSV), decoded as they are read: memory stays bounded.

    Args:
        path: the file.
        limit: size limit [bytes].
        max_line: the longest line allowed [characters].

    Yields:
        str, each line with its line end (the last one may have none); no BOM.

    Raises:
        InputError: as `read_text`, or a line longer than `max_line` (its number named).
    """
    with open_regular(path, limit) as f:
        decoder = codecs.getincrementaldecoder("utf-8")()
        consumed, line, carry = 0, 1, ""  # bytes read, number of the line in `carry`
        while True:
            try:
                chunk = f.read(_CHUNK)
            except OSError as exc:
                raise InputError(f"cannot read: {exc.strerror or exc}", file=path) from None
            if consumed == 0 and chunk.startswith(_BOM):
                chunk, consumed = chunk[len(_BOM):], len(_BOM)
            pending = decoder.getstate()[0]
            try:
                text = decoder.decode(chunk, final=not chunk)
            except UnicodeDecodeError as exc:
                raise _not_utf8(path, pending + chunk, exc.start, consumed - len(pending),
                                line) from None
            consumed += len(chunk)
            if consumed > limit:
                raise InputError(f"is more than the limit of {limit} bytes", file=path)
            parts = (carry + text).split("\n")
            carry = parts.pop()
            for part in parts:
                if len(part) >= max_line:
                    raise InputError(f"line longer than {max_line} characters", file=path,
                                     line=line)
                line += 1
                yield part + "\n"
            if len(carry) >= max_line:
                raise InputError(f"line longer than {max_line} characters", file=path, line=line)
            if not chunk:
                break
        if carry:
            yield carry


class _SafeLoader(yaml.SafeLoader):
    """PyYAML's safe loader, without aliases and with a nesting limit.

    An alias bomb expands exponentially; the composer recurses once per level.
    """

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, f"aliases (*{event.anchor}) are not allowed", event.start_mark)
        depth = getattr(self, "_depth", 0)
        if depth >= MAX_YAML_DEPTH:
            raise yaml.composer.ComposerError(
                None, None, f"nested more than {MAX_YAML_DEPTH} levels deep",
                self.peek_event().start_mark)
        self._depth = depth + 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth = depth


# YAML 1.2 reads a plain 1e3 or 2E-5 as a number; PyYAML (YAML 1.1) would make it a string
_FLOAT_1_2 = re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$")
_SafeLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_1_2, list("-+0123456789."))


def load_yaml(path, limit=MAX_TEXT_BYTES):
    """Parse a YAML file safely: plain data only, no aliases, bounded size and nesting.

    Args:
        path: the file.
        limit: size limit [bytes].

    Returns:
        The document (dict, list, str, int, float, bool or None).

    Raises:
        InputError: as `read_text`, or malformed YAML (its line named).
    """
    return load_yaml_with_lines(path, limit)[0]


def load_yaml_with_lines(path, limit=MAX_TEXT_BYTES):
    """Like `load_yaml`, with the 1-based line of each top-level key (for messages).

    Returns:
        ``(document, {key: line})``; the dict is empty unless the document is a mapping.
    """
    text = read_text(path, limit)
    loader = _SafeLoader(text)
    try:
        node = loader.get_single_node()
        data = None if node is None else loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc)
        raise InputError(f"malformed YAML: {' '.join(str(problem).split())}", file=path,
                         line=None if mark is None else mark.line + 1) from None
    except (ValueError, RecursionError) as exc:  # e.g. an integer of more than 4300 digits
        raise InputError(f"malformed YAML: {' '.join(str(exc).split())[:200]}",
                         file=path) from None
    finally:
        loader.dispose()
    lines = {}
    if isinstance(node, yaml.MappingNode):
        lines = {k.value: k.start_mark.line + 1 for k, _ in node.value
                 if isinstance(k, yaml.ScalarNode)}
    return data, lines
