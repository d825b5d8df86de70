"""The CAN side: the DBC (package data, the one source of frames), frame codec and E2E
protection, frame-bit math and bus statistics, the simulated bus and the python-can
transport."""
