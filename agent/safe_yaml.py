"""YAML from files a user hands the agent: bounded in size, depth and expansion, no duplicates.

``yaml.safe_load`` builds no objects, but it still follows a document wherever it goes: an
alias bomb (anchors referencing anchors) expands to billions of nodes, 5000 nested brackets
overflow the composer's recursion, and a repeated key silently replaces the first. This
loader refuses each of these with a :class:`YamlLimitError` naming the line.
"""

from __future__ import annotations

import yaml

from agent.errors import InputError

#: limits that no legitimate cell config, recording header or model manifest comes near
MAX_BYTES = 4 * 1024 * 1024
MAX_DEPTH = 32
MAX_NODES = 200_000  # after expanding aliases


class YamlLimitError(InputError):
    """A YAML document refused before it is used; the message is one line."""


def short(value, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, for error messages about hostile input."""
    try:
        text = repr(value)
    except Exception:  # a value whose repr fails is reported by its type
        text = f"<{type(value).__name__}>"
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


class _Loader(yaml.SafeLoader):
    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise YamlLimitError(f"line {mark.line + 1}: nested more than {MAX_DEPTH} levels deep")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                if isinstance(key_node, yaml.ScalarNode):
                    key = key_node.value
                    if key in seen:
                        raise YamlLimitError(f"line {key_node.start_mark.line + 1}: duplicate key {short(key)} "
                                             f"(first at line {seen[key] + 1})")
                    seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


def _children(node) -> list:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _expanded_size(root) -> int:
    """Nodes of the document with every alias expanded; a recursive alias counts as too many."""
    done: dict[int, int] = {}
    active: set[int] = set()
    stack = [(root, False)]
    while stack:  # post-order without recursion: a node's size once its children's are known
        node, children_done = stack.pop()
        key = id(node)
        if children_done:
            active.discard(key)
            done[key] = min(1 + sum(done[id(c)] for c in _children(node)), MAX_NODES + 1)
            continue
        if key in done:
            continue
        if key in active:  # a node that contains itself expands without end
            return MAX_NODES + 1
        active.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in _children(node) if id(c) not in done)
    return done[id(root)]


def load(data: bytes | str, max_bytes: int = MAX_BYTES):
    """Parse one YAML document within the limits.

    Raises :class:`YamlLimitError` (over a limit, not UTF-8) or ``yaml.YAMLError`` (syntax).
    """
    if isinstance(data, bytes):
        if len(data) > max_bytes:
            raise YamlLimitError(f"{len(data)} bytes, more than the {max_bytes} this reader accepts")
        try:
            data = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise YamlLimitError(f"not UTF-8 text (byte {exc.start})") from None
    elif len(data) > max_bytes:
        raise YamlLimitError(f"{len(data)} characters, more than the {max_bytes} this reader accepts")
    if "\x00" in data:
        raise YamlLimitError("not text (it holds NUL characters)")
    loader = _Loader(data)
    try:
        root = loader.get_single_node()
        if root is None:
            return None
        if _expanded_size(root) > MAX_NODES:
            raise YamlLimitError(f"more than {MAX_NODES} values once its aliases are expanded")
        return loader.construct_document(root)
    except RecursionError:
        raise YamlLimitError(f"nested more than {MAX_DEPTH} levels deep") from None
    finally:
        loader.dispose()
