"""The distributed runtime: every robot's controller in its own process, over Zenoh.

Optional: ``pip install '.[runtime]'`` (eclipse-zenoh). The link abstraction and the proxies
(coforce.runtime.link) need no network; coforce.runtime.zenoh_link and .nodes do.
"""
