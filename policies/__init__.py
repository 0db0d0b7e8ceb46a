"""fino-twin's closed loop: where the twin and the monitor meet (recovery env, policies, CLI)."""
