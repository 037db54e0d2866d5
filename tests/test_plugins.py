"""The one loader of "package.module:Class" plug-ins (predictors, handover policies): each way a spec can be
wrong is one line naming the key, the spec and what is missing."""

import pytest

from sim.plugins import load_class


class Complete:
    def reset(self):
        pass

    def step(self):
        pass


class Half:
    def reset(self):
        pass


NOT_A_CLASS = 3


@pytest.mark.parametrize("spec, message", [
    ("no_colon", r"widget 'no_colon': expected \"package.module:Class\""),
    ("no_such_module_abc:X", r"widget 'no_such_module_abc:X': cannot import module 'no_such_module_abc' "
                             r"\(ModuleNotFoundError: .*\); is it on PYTHONPATH or installed\?"),
    (f"{__name__}:Missing", rf"widget '{__name__}:Missing': module '{__name__}' has no 'Missing'"),
    (f"{__name__}:NOT_A_CLASS", r"NOT_A_CLASS is not a class \(it is a int\)"),
    (f"{__name__}:Half", r"class Half has no step method; the protocol is reset\(\), step\(\)"),
])
def test_each_bad_spec_is_named_with_what_is_missing(spec, message):
    with pytest.raises(LookupError, match=message):
        load_class(spec, "widget", ("reset", "step"), "reset(), step()", LookupError)


def test_a_complete_class_and_a_nested_one_load():
    assert load_class(f"{__name__}:Complete", "widget", ("reset", "step"), "") is Complete
    assert load_class("sim.plugins:load_class.__class__", "widget", ("__call__",), "").__name__ == "function"
