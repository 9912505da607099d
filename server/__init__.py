"""The lab around the solver: CLI, job server, REST API, viewer and exporters."""

__version__ = "0.1.0"
