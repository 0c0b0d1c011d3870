"""Scenarios as typed, frozen tables: types, loading, the registry, the built-ins."""
