"""The test hooks: `quadtune._panic` is built only with the cargo feature
`test-hooks`. scripts/python-check.sh runs every test on the public wheel
(what `pip install ./crates/python` builds), where the hooks must be
absent, then this file again on a wheel built with them
(QUADTUNE_TEST_HOOKS=1)."""

import os

import pytest

import quadtune

HOOKS = os.environ.get("QUADTUNE_TEST_HOOKS") == "1"


@pytest.mark.skipif(HOOKS, reason="the wheel under test is built with the test hooks")
def test_the_public_module_has_no_test_hooks():
    assert not hasattr(quadtune, "_panic")
    private = [n for n in dir(quadtune) if n.startswith("_") and not n.startswith("__")]
    assert private == []


@pytest.mark.skipif(not HOOKS, reason="needs a wheel built with --features test-hooks")
def test_a_panic_is_a_python_exception():
    with pytest.raises(RuntimeError, match="internal error \\(a bug\\): on purpose"):
        quadtune._panic("on purpose")
    # And the module works after it.
    assert quadtune.assess("paper")["stable"] is True
