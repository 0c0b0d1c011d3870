"""Writers of a run's outputs: tables (CSV, JSON), figures."""
