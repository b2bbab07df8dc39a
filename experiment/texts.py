"""Participant-facing texts, taken verbatim from protocol.md.

The protocol marks each text with ``<!-- participant:NAME -->`` … ``<!-- /participant -->``;
the app shows exactly those lines, so the protocol and the screens cannot disagree.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from soclab.common.errors import BadInput

DEFAULT_PROTOCOL = Path(__file__).with_name("protocol.md")
REQUIRED = ("consent", "instructions", "break", "end")
_BLOCK = re.compile(r"<!--\s*participant:(\w+)\s*-->\n(.*?)<!--\s*/participant\s*-->", re.S)


@dataclass(frozen=True)
class ParticipantTexts:
    blocks: dict[str, str]
    source: str

    @classmethod
    def load(cls, path: str | Path | None = None) -> ParticipantTexts:
        p = Path(path) if path else DEFAULT_PROTOCOL
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise BadInput(
                f"{p}: cannot read the protocol with the participant texts: {exc.strerror}"
            ) from None
        blocks = {name: body.strip() for name, body in _BLOCK.findall(text)}
        missing = [n for n in REQUIRED if n not in blocks]
        if missing:
            raise BadInput(
                f"{p}: missing participant text block(s) {', '.join(missing)} (<!-- participant:NAME -->)"
            )
        return cls(blocks, str(p))

    def lines(self, name: str) -> list[str]:
        """The block as paragraphs (blank-line separated), whitespace normalised."""
        return [" ".join(para.split()) for para in self.blocks[name].split("\n\n")]
