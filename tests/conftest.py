def pytest_configure(config):
    config.addinivalue_line("markers", "system: starts processes, networks or a browser")
