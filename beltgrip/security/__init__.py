"""Transport security for the bus: test/deployment certificates and the access-control
configuration (who may publish what) for Zenoh's mutual TLS and ACL."""
