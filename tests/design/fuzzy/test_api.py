"""The curated public API: every name resolves and carries a numpydoc-style docstring."""

from __future__ import annotations

import inspect

import fuzzimp.design.fuzzy as fuzzy


def test_every_public_name_is_documented() -> None:
    missing = []
    for name in fuzzy.__all__:
        obj = getattr(fuzzy, name)
        if inspect.isfunction(obj):
            doc = inspect.getdoc(obj) or ""
            signature = inspect.signature(obj)
            takes_arguments = len(signature.parameters) > 0
            returns_value = signature.return_annotation not in ("None", None)
            if not doc or (takes_arguments and "Parameters" not in doc) or (returns_value and "Returns" not in doc):
                missing.append(name)
        elif inspect.isclass(obj) and not (inspect.getdoc(obj) or "").strip():
            missing.append(name)
    assert missing == []


def test_functions_in_the_api_have_type_hints() -> None:
    untyped = [
        name
        for name in fuzzy.__all__
        if inspect.isfunction(getattr(fuzzy, name)) and "return" not in getattr(fuzzy, name).__annotations__
    ]
    assert untyped == []
