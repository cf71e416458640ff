"""Client strings (ids, names) as XML 1.0 can carry them, for the KML and GPX writers."""

from __future__ import annotations

import re

__all__ = ["xml_text"]

#: Characters XML 1.0 forbids (section 2.2): C0 controls but tab, LF and CR, lone surrogates, U+FFFE/U+FFFF.
_NOT_XML = re.compile("[^\t\n\r\u0020-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def xml_text(text: str) -> str:
    """``text`` with every character XML 1.0 forbids replaced by U+FFFD (the replacement character)."""
    return _NOT_XML.sub("\ufffd", text)
