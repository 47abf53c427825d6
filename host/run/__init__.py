"""One run: its settings and record, the control loop, the session around it, metrics, output."""
