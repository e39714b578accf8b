"""Runtime: the subsystem service, the coordinator loop, results, and the local runner."""
