"""Suite-wide: Ctrl-C as in a fresh interpreter. A suite started in the background by a non-interactive
shell (`.ci/run &`, nohup) inherits SIGINT ignored, and so would every process it starts; the tests of
Ctrl-C handling and of stopping children with SIGINT need Python's default."""

import signal

signal.signal(signal.SIGINT, signal.default_int_handler)
