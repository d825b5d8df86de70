"""pytest plugin for the mutant runs of `make mutation` (pyhil/tools/mutation.py loads it with -p).

After Hypothesis has loaded the profile named by --hypothesis-profile, this loads a copy
of it without the shrink phase and without the example database: a mutant is killed by
the first failing example, and shrinking it (tens of seconds for a state machine) would
only make the report nicer. Whether a mutant is killed does not change; with
--hypothesis-seed the examples tried are the same on every run.
"""

from __future__ import annotations

import pytest


@pytest.hookimpl(trylast=True)
def pytest_configure(config: pytest.Config) -> None:
    from hypothesis import Phase, settings

    base = settings.default
    settings.register_profile("pyhil-mutation", parent=base, database=None,
                              phases=[p for p in base.phases if p is not Phase.shrink])
    settings.load_profile("pyhil-mutation")
