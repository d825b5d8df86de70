"""The rig: scenarios and drive cycles, the sensor/actuator mapping every bus uses, the
rig's nodes, the closed-loop runner, fault injection and checks, the independent safety
monitor, and trace files."""
