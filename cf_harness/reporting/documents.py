"""Generated sections of hand-written documents (docs/RESULTS.md, docs/PERFORMANCE.md, ...)."""

from __future__ import annotations

from pathlib import Path


def markers(name: str = "") -> tuple[str, str]:
    """The begin and end markers of the generated block ``name`` ("" the document's one)."""
    tag = f"generated:{name}" if name else "generated"
    return f"<!-- {tag}:begin -->", f"<!-- {tag}:end -->"


def replace_generated(doc: Path, generated: str, title: str, name: str = "") -> None:
    """Put ``generated`` between the markers of block ``name`` of ``doc``, keeping the text
    around them.

    A document without those markers gets them appended; a missing one is created with
    ``title``.
    """
    begin, end = markers(name)
    block = f"{begin}\n\n{generated.strip()}\n\n{end}"
    text = doc.read_text() if doc.exists() else f"# {title}\n\n{begin}\n{end}\n"
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        text = head + block + rest.split(end, 1)[1]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(text)
