"""``wallsim view``: a browser (or PNG) view of a running simulation.

node.py (the command), scene.py (the world model fed by Zenoh), http.py (HTTP, JSON API,
Server-Sent Events), snapshot.py (matplotlib PNG), static/ (the page). The contract between
the process and its page is INTERFACE.md; the user's guide is docs/viewer.md.
"""
