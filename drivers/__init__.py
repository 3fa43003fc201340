"""Adapters to real hardware behind small interfaces (see agent.kernel.interfaces)."""
