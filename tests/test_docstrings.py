"""Every public function and class documents each of its arguments (numpydoc)."""

import inspect

import pytest
from numpydoc.docscrape import ClassDoc, FunctionDoc

import safeteleop

PUBLIC = [
    getattr(safeteleop, name)
    for name in safeteleop.__all__
    if callable(getattr(safeteleop, name))
    and not isinstance(getattr(safeteleop, name), type(safeteleop.Method))
]


def documented_names(doc):
    names = set()
    # A dataclass may document its fields (its constructor's arguments) as Attributes.
    for param in [*doc["Parameters"], *doc["Attributes"]]:
        for name in param.name.replace("*", "").split(","):
            names.add(name.strip())
    return names


@pytest.mark.parametrize("item", PUBLIC, ids=lambda item: item.__name__)
def test_arguments_are_documented(item):
    if inspect.isclass(item):
        if item.__doc__ is None or getattr(item, "_is_protocol", False):
            return
        doc = ClassDoc(item)
        signature = inspect.signature(item.__init__)
    else:
        doc = FunctionDoc(item)
        signature = inspect.signature(item)
    generic = {"args", "kwargs"}  # an inherited (*args, **kwargs): nothing of its own
    names = set(signature.parameters) - {"self"}
    expected = set() if names == generic else names
    missing = expected - documented_names(doc)
    assert not missing, f"{item.__name__} does not document {sorted(missing)}"
    assert doc["Summary"], f"{item.__name__} has no summary line"
