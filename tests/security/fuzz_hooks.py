"""schemathesis hooks for the studio's OpenAPI (loaded by tests/security/fuzz_support.py).

``format: printable-text`` is this API's own string format (`server.web.models.PRINTABLE`): the
fuzzer draws such strings from every Unicode category the format allows and keeps those that
`server.web.models.printable_text` accepts, so valid-data checks send valid names and notes.
"""

from __future__ import annotations

import schemathesis
from hypothesis import strategies as st

from server.web.models import PRINTABLE, printable_text

REFUSED_CATEGORIES = ("Cc", "Cs", "Co", "Cn", "Zl", "Zp")


def _accepted(text: str) -> bool:
    try:
        printable_text(text, "text")
    except ValueError:
        return False
    return True


schemathesis.openapi.format(
    PRINTABLE["format"],
    st.text(st.characters(exclude_categories=REFUSED_CATEGORIES), min_size=1, max_size=64).filter(
        _accepted
    ),
)
