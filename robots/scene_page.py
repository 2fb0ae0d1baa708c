"""The HTML page of a playback scene: meshcat's viewer and the page text (title, runs, legend).

One page for both ways a scene is shown: the standalone file (:meth:`robots.viewer.PlaybackScene.save_html`:
meshcat's viewer script and every command inside) and the live view (served by the loopback
meshcat server of :func:`robots.viewer.live_visualizer`: the script from the server, the
commands over its websocket). meshcat draws text only as textures in the 3-D scene, so the
text is HTML beside its canvas: a command ``set_property`` at ``/cdsp/overlay/<section>/<key>``
(property ``overlay``, value ``{"text", "color", "state"}``) sets one line of a section, and the
page takes it before meshcat does. Nothing here imports meshcat: the server builds no scene.
"""

from __future__ import annotations

import html

#: The page text's sections, top to bottom.
SECTIONS = ("title", "runs", "legend")
#: Where the page text's commands live (``set_property`` paths).
OVERLAY_PATH = "/cdsp/overlay"

_STYLE = """
body { margin: 0; }
#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
#cdsp-overlay { position: absolute; left: 0; top: 0; max-width: 46vw; padding: 8px 12px; margin: 8px;
  font: 13px/1.35 sans-serif; color: #111; background: rgba(255, 255, 255, 0.85); border-radius: 6px; }
#cdsp-title { font-weight: bold; font-size: 14px; }
#cdsp-runs, #cdsp-legend { margin-top: 6px; }
.cdsp-swatch { display: inline-block; width: 18px; height: 4px; margin: 0 6px 3px 0; vertical-align: middle; }
.cdsp-failed { color: #b00020; font-weight: bold; }
.cdsp-running { color: #555; font-style: italic; }
"""

# The page takes the overlay commands before meshcat (which would make them empty scene nodes).
_OVERLAY_JS = """
var cdspLines = {};
function cdspLine(section, key, value) {
  var box = document.getElementById("cdsp-" + section);
  if (!box) { return; }
  var id = section + "/" + key, line = cdspLines[id];
  if (!line) {
    line = document.createElement("div");
    line.appendChild(document.createElement("span"));
    line.appendChild(document.createElement("span"));
    box.appendChild(line);
    cdspLines[id] = line;
  }
  line.className = "cdsp-line" + (value.state ? " cdsp-" + value.state : "");
  line.children[0].className = value.color ? "cdsp-swatch" : "";
  line.children[0].style.background = value.color || "";
  line.children[1].textContent = value.text;
}
var meshcatCommand = viewer.handle_command.bind(viewer);
viewer.handle_command = function (cmd) {
  if (cmd.type === "set_property" && cmd.path.indexOf("%(path)s/") === 0) {
    var parts = cmd.path.split("/").filter(function (p) { return p.length > 0; });
    cdspLine(parts[2], parts.slice(3).join("/"), cmd.value);
    return;
  }
  meshcatCommand(cmd);
};
""" % {"path": OVERLAY_PATH}

_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>{style}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="cdsp-overlay">{sections}</div>
{viewer_script}
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
{overlay}
{commands}
</script>
</body>
</html>
"""

# The standalone file's commands: one array of base64 msgpack blobs, decoded in order on load
# (the meshcat server's static page uses one fetch() per command; this needs no fetch).
_EMBEDDED = """var commands = [
{blobs}
];
for (var i = 0; i < commands.length; i++) {{
  var text = atob(commands[i]);
  var bytes = new Uint8Array(text.length);
  for (var j = 0; j < text.length; j++) {{ bytes[j] = text.charCodeAt(j); }}
  viewer.handle_command_bytearray(bytes);
}}"""


def _page(title: str, viewer_script: str, commands: str) -> str:
    sections = "".join(f'<div id="cdsp-{name}"></div>' for name in SECTIONS)
    return _PAGE.format(title=html.escape(title), style=_STYLE, sections=sections, viewer_script=viewer_script,
                        overlay=_OVERLAY_JS, commands=commands)  # fmt: skip


def standalone_page(title: str, script: str, blobs: list[str]) -> str:
    """The standalone file: meshcat's viewer ``script`` and the commands (base64 msgpack ``blobs``) inside."""
    embedded = _EMBEDDED.format(blobs=",\n".join(f'"{blob}"' for blob in blobs))
    return _page(title, f"<script>\n{script}\n</script>", embedded)


def live_page(title: str) -> str:
    """The live view's page: the viewer script from the server (``/static/main.min.js``), the commands over its websocket."""
    connect = 'try { viewer.connect(); } catch (e) { console.info("not connected to the meshcat server: ", e); }'
    return _page(title, '<script type="text/javascript" src="main.min.js"></script>', connect)
