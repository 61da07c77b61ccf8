"""``coforce view``: a run in 3-D in the browser (viser, the ``[view]`` extra).

``serve(scene)`` draws a :class:`~coforce.results.scene.Scene` (the arms from their URDF
visuals, point robots as spheres, the surface as it moves, the load, the force arrows, the
desired path) and plays it back with a timeline, play/pause and a speed selector, until Ctrl-C.
``open_view`` does the same and returns at once (a :class:`Viewer` to ``close()``);
``save_html`` writes the playback as one self-contained HTML file. docs/viewer.md has the rest.
"""

from __future__ import annotations

import time

from coforce import interrupts
from coforce.results.scene import Scene
from coforce.view.viewer import (
    MAX_FPS,
    SceneView,
    Viewer,
    force_scale,
    frame_indices,
    need_viser,
    open_view,
    save_html,
)

__all__ = [
    "MAX_FPS",
    "SceneView",
    "Viewer",
    "force_scale",
    "frame_indices",
    "need_viser",
    "open_view",
    "save_html",
    "serve",
]


def serve(
    scene: Scene,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    autoplay: bool = True,
    on_ready=None,
) -> None:
    """Serve ``scene`` on http://host:port until Ctrl-C or SIGTERM (KeyboardInterrupt, or the
    interrupt coforce.interrupts raises, propagates after the server is stopped).
    ``on_ready(viewer)`` is called once it serves (the CLI prints the address there)."""
    viewer = open_view(scene, host=host, port=port, autoplay=autoplay)
    try:
        if on_ready is not None:
            on_ready(viewer)
        while True:
            interrupts.check()
            time.sleep(0.2)
    finally:
        viewer.close()
