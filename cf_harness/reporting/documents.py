"""Generated sections of hand-written documents (docs/RESULTS.md, docs/PERFORMANCE.md)."""
from __future__ import annotations

from pathlib import Path

BEGIN, END = "<!-- generated:begin -->", "<!-- generated:end -->"


def replace_generated(doc: Path, generated: str, title: str) -> None:
    """Put ``generated`` between the markers of ``doc``, keeping the text around them.

    A document without markers gets them appended; a missing one is created with ``title``.
    """
    block = f"{BEGIN}\n\n{generated.strip()}\n\n{END}"
    text = doc.read_text() if doc.exists() else f"# {title}\n\n{BEGIN}\n{END}\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + block + rest.split(END, 1)[1]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(text)
