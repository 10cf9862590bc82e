"""The test suite's one marker: ``system`` tests start processes, networks or a browser.

    pytest -m "not system"    the fast, pure tests (engine, controller, maps, metrics, ...)
    pytest                    everything (``make test``)
"""


def pytest_configure(config):
    config.addinivalue_line("markers", "system: starts processes, networks or a browser")
