"""Quasi-static plant models of the PHSB (paper section 3)."""
