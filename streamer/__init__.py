"""The real-time side: configuration and jobs, sampler, scheduler, watchdog, daemon and CLI."""
