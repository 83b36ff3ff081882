"""A serverless Meshcat window: records the scene and writes it as one standalone HTML file.

``meshcat.Visualizer(window=RecordingWindow())`` accepts the same commands as a live
viewer (Pinocchio's ``MeshcatVisualizer`` included); ``Visualizer.static_html()`` then asks
the window for the scene, as it would ask a Meshcat server.  The page inlines Meshcat's
viewer script (three.js included) and every command as a ``data:`` URL, so it plays from
``file://`` with no server and no network.  Unlike meshcat 0.3.2's server, the animation
command is replayed last, after the objects it moves exist.
"""

from __future__ import annotations

import base64
from pathlib import Path
from typing import Any

import umsgpack
from meshcat.servers.tree import SceneTree, find_node, walk
from meshcat.servers.zmqserver import VIEWER_ROOT

_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>body {{margin: 0;}} #meshcat-pane {{width: 100vw; height: 100vh; overflow: hidden;}}
</style></head>
<body>
<div id="meshcat-pane"></div>
<script>
{script}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
window.viewer = viewer;
window.qm_pin_commands = [
{commands}
];
window.qm_pin_ready = (async function () {{
  for (const url of window.qm_pin_commands) {{
    const buffer = await (await fetch(url)).arrayBuffer();
    viewer.handle_command_bytearray(new Uint8Array(buffer));
  }}
  return true;
}})();
</script>
</body>
</html>
"""


def _split(path: str) -> list[str]:
    return [part for part in path.split("/") if part]


class RecordingWindow:
    """Stand-in for meshcat's ``ViewerWindow`` that keeps the scene in memory."""

    web_url = None
    server_proc = None

    def __init__(self) -> None:
        self.tree = SceneTree()
        self.animation: bytes | None = None

    def send(self, command: Any) -> None:
        """Apply one meshcat command (anything with ``lower()``) to the recorded scene."""
        data = command.lower()
        packed = umsgpack.packb(data)
        kind, path = data["type"], _split(data.get("path", ""))
        if kind == "set_animation":
            self.animation = packed
        elif kind == "set_object":
            node = find_node(self.tree, path)
            node.object, node.properties = packed, []
        elif kind == "set_transform":
            find_node(self.tree, path).transform = packed
        elif kind == "set_property":
            find_node(self.tree, path).properties.append(packed)
        elif kind == "delete":
            self._delete(path)

    def _delete(self, path: list[str]) -> None:
        if not path:
            self.tree, self.animation = SceneTree(), None
            return
        parent = find_node(self.tree, path[:-1])
        parent.pop(path[-1], None)

    def commands(self) -> list[bytes]:
        """The recorded commands in replay order (objects, properties, transforms, animation)."""
        out: list[bytes] = []
        for node in walk(self.tree):
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
        if self.animation is not None:
            out.append(self.animation)
        return out

    def get_scene(self, title: str = "qm-pin viewer") -> str:
        """The standalone HTML page of the recorded scene (what ``static_html()`` returns)."""
        script = (Path(VIEWER_ROOT) / "main.min.js").read_text(encoding="utf-8")
        urls = ",\n".join(
            f'"data:application/octet-binary;base64,{base64.b64encode(c).decode("ascii")}"'
            for c in self.commands())
        return _PAGE.format(title=title, script=script, commands=urls)

    def connect_zmq(self) -> None:  # pragma: no cover - interface parity only
        """Nothing to connect: there is no server."""

    def close(self) -> None:
        """Nothing to close."""
