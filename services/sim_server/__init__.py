"""The sim server: one LocomotionEnv answering the PRIOR protocol over Zenoh (see PROTOCOL.md)."""
