"""Node support every EHA node uses: runtime, polled subscriptions, real time, topics."""
