"""Developer tools on a checkout, each a `pyhil` subcommand: the HIL regression, golden
vectors on the emulated MCU, the bench, the demo drive and mutation testing."""
