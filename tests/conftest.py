import pytest


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "system: starts processes, networks or a browser")
