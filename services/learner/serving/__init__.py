"""What a trained policy is served and stored as: the inference path (policy.py), the policy API over
Zenoh (policy_server.py), ONNX export, checkpoints, shipped policies by name, and the status and
estimates streams the learner publishes."""
