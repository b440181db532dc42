"""Nodes: thin shells (subscribe, call pure logic, publish) and the runtime they share."""
