"""The HIL regression as a product (`pyhil regress SUITE`): scenarios with pass
criteria (expect), baselines, JUnit XML and Markdown/HTML reports (suite)."""
