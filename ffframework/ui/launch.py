"""Starting the web UI next to a run (``ffusion run ... ui=web``) or on a saved map.

Config keys (``conf/run.yaml``): ``ui`` (``none`` | ``web``) and the ``web`` block:
``host`` (default 127.0.0.1), ``port`` (0 picks a free one), ``allowed_hosts``
(further names the server is reached by, for the ``Host`` check), ``token_file``
(a file holding the access token), ``head`` (label head used for overlays),
``overlay_width``, ``frame_delay_s`` (lockstep replay pace, so a person can click
while it runs) and ``keep_open_s`` (seconds to keep serving the final map after
the run; a negative value serves until Ctrl-C).

``ffusion label map=PATH ui=web`` (``conf/label.yaml``) takes the same ``host``,
``port``, ``allowed_hosts``, ``token_file``, ``overlay_width`` and ``keep_open_s``
(default -1: until Ctrl-C); its overlays are always the semantic head's (:class:`LabelUI`).

The access token is never part of the config (Hydra writes the config into the
output directory's ``.hydra/`` and runs store it in ``map.pt``; a command line is
visible to every user of the machine): it comes from the file ``web.token_file``,
else from the environment variable ``FFUSION_WEB_TOKEN``, else it is generated.
``web.token`` is refused, on the command line before Hydra writes anything
(:func:`check_web_overrides`) and in a config file when the UI starts.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

UI_CHOICES = ("none", "web")
#: Environment variable holding the web UI's access token.
TOKEN_ENV = "FFUSION_WEB_TOKEN"
_TOKEN_HELP = (
    f"put the token into the environment variable {TOKEN_ENV} or into a file named by "
    "web.token_file=PATH, or leave both unset to have one generated and printed"
)


def _get(node: Any, key: str, default: Any) -> Any:
    value = node.get(key) if node is not None and hasattr(node, "get") else None
    return default if value is None else value


def check_ui_choice(ui: Any) -> str:
    """The ``ui`` setting, validated.

    Raises:
        ValueError: ``ui`` is not one of :data:`UI_CHOICES`.
    """
    name = "none" if ui in (None, False) else str(ui)
    if name not in UI_CHOICES:
        raise ValueError(f"ui={name!r} is not known; choose one of {', '.join(UI_CHOICES)}")
    return name


def _token_in_config_message(value: Any) -> str:
    if value == "":
        return (
            "web.token='' is refused: the web UI always requires an access token "
            f"(an empty one would switch authentication off); {_TOKEN_HELP}"
        )
    return (
        "web.token is not accepted: a token in the config is written in plain text into "
        f".hydra/config.yaml and map.pt and shows in the process list; {_TOKEN_HELP}"
    )


def check_web_overrides(overrides: Sequence[str]) -> None:
    """Refuse ``web.token=...`` on the command line, before Hydra saves the overrides.

    Raises:
        ValueError: An override sets ``web.token`` (the message says where the token goes).
    """
    for ov in overrides:
        key, sep, value = ov.partition("=")
        key = key.lstrip("+~")
        if sep and key == "web.token" and value not in ("null", "~"):
            raise ValueError(_token_in_config_message(value.strip("'\"")))
        if sep and key == "web" and "token:" in value.replace(" ", ""):  # web={token: ...}
            raise ValueError(_token_in_config_message(None))


def redact_saved_config(secret: str, out_dir: str | Path | None = None) -> list[Path]:
    """Replace ``secret`` by ``<redacted>`` in the config files Hydra saved for this job.

    Args:
        secret: The text to remove (ignored when shorter than 4 characters: too likely
            to match something else).
        out_dir: The job's output directory; None = Hydra's runtime output directory.

    Returns:
        The files rewritten.
    """
    if out_dir is None:
        from ffframework.io.job import hydra_output_dir

        out_dir = hydra_output_dir()
    if out_dir is None or len(secret) < 4:
        return []
    changed = []
    for name in ("config.yaml", "overrides.yaml", "hydra.yaml"):
        path = Path(out_dir) / ".hydra" / name
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            continue
        if secret in text:
            path.write_text(text.replace(secret, "<redacted>"), encoding="utf-8")
            changed.append(path)
    return changed


def web_token(web: Any, environ: Any = None) -> str | None:
    """The access token the user chose: ``web.token_file``, else ``FFUSION_WEB_TOKEN``.

    Args:
        web: The ``web`` config block.
        environ: The environment (default ``os.environ``).

    Returns:
        The token, or None to have one generated.

    Raises:
        ValueError: ``web.token`` is set (the config is saved in plain text; the saved
            copies are redacted first), the token file cannot be read, or the token is
            unusable (empty, short, odd characters).
    """
    from ffframework.ui.server import check_token

    environ = os.environ if environ is None else environ
    value = web.get("token") if web is not None and hasattr(web, "get") else None
    if value is not None:
        redact_saved_config(str(value))
        raise ValueError(_token_in_config_message(value))
    token_file = _get(web, "token_file", None)
    if token_file:
        path = Path(str(token_file)).expanduser()
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"web.token_file: cannot read the token from {path}: {exc}") from exc
        return check_token(lines[0].strip() if lines else "", f"the token in {path}")
    if TOKEN_ENV in environ:
        return check_token(environ[TOKEN_ENV], TOKEN_ENV)
    return None


def start_web_ui(session: Any, web: Any) -> Any:
    """Serve ``session`` with the ``web`` block's settings; prints the address with the token.

    Returns:
        The started :class:`ffframework.ui.server.WebUI`.

    Raises:
        SystemExit: The token or ``web.allowed_hosts`` is unusable (a one-line message).
    """
    from ffframework.ui.server import WebUI

    hosts = _get(web, "allowed_hosts", ())
    if isinstance(hosts, str):
        hosts = [hosts]
    try:
        ui = WebUI(
            session,
            host=str(_get(web, "host", "127.0.0.1")),
            port=int(_get(web, "port", 8765)),
            token=web_token(web),
            allowed_hosts=[str(h) for h in hosts],
        ).start()
    except ValueError as exc:
        raise SystemExit(f"ffusion web UI: {exc}") from None
    print(f"ffusion web UI: {ui.url}", flush=True)
    return ui


def keep_open(seconds: float, message: str) -> None:
    """Return after ``seconds``; when negative, print ``message`` and wait for Ctrl-C."""
    try:
        if seconds < 0:
            print(f"ffusion web UI: {message}", flush=True)
            while True:
                time.sleep(1)
        elif seconds > 0:
            time.sleep(seconds)
    except KeyboardInterrupt:
        pass


class RunUI:
    """The web UI of one run: server, session and the pacing hook.

    Args:
        cfg: The run config (``ui`` and ``web`` keys).
        system: The online system.
        out_dir: The run's output directory (Save map / Export mesh write there).
        frames_total: Frames the run will process.
    """

    def __init__(
        self, cfg: Any, system: Any, out_dir: str | Path, frames_total: int | None
    ) -> None:
        # imported here: fastapi/uvicorn (the `ui` extra) are only needed with ui=web
        from ffframework.ui.system_session import SystemSession

        web = cfg.get("web") if hasattr(cfg, "get") else None
        out = Path(out_dir)
        self.session = SystemSession(
            system,
            head=str(_get(web, "head", "feature_nn")),
            frames_total=frames_total,
            map_path=out / "map.pt",
            export_dir=out / "export",
            overlay_width=int(_get(web, "overlay_width", 160)),
        )
        self.frame_delay_s = float(_get(web, "frame_delay_s", 0.0))
        self.keep_open_s = float(_get(web, "keep_open_s", 0.0))
        if self.frame_delay_s > 0:
            system.hooks.append(self._pace)
        self.ui = start_web_ui(self.session, web)

    def _pace(self, frame_index: int, items: dict[str, Any]) -> None:
        time.sleep(self.frame_delay_s)

    def finish(self) -> None:
        """Mark the run finished, keep serving for ``keep_open_s`` seconds, then stop."""
        self.session.finish()
        try:
            keep_open(self.keep_open_s, "run finished; serving the final map until Ctrl-C")
        finally:
            self.session.close()
            self.ui.stop()


def start_run_ui(
    cfg: Any, system: Any, out_dir: str | Path, frames_total: int | None
) -> RunUI | None:
    """Start the UI when ``cfg.ui == "web"``; None for ``ui=none``."""
    if check_ui_choice(cfg.get("ui")) == "none":
        return None
    return RunUI(cfg, system, out_dir, frames_total)


class LabelUI:
    """The web UI on a saved map (``ffusion label map=PATH ui=web``): no SLAM runs.

    Args:
        cfg: The label config (``web`` block, ``seed``, ``chunk``).
        saved_map: The map (:class:`ffframework.mapfile.saved.SavedMap`), with the clicks
            of ``clicks=FILE`` already trained in when given.
        out_dir: Output directory: "Save map" writes ``map.pt``, "Export mesh" the
            labelled ``mesh.ply`` / ``points.ply`` / ``classes.json`` there.
        settings: Training per click (:class:`ffframework.labels.offline.RelabelSettings`).
        mesh: Mesh settings of the export.
        points: Point settings of the export.
        modified: The map already differs from its file (clicks from a file).
        text: Text-query settings of the page's text box
            (:class:`ffframework.labels.text.TextQuerySettings`); None: defaults.
    """

    def __init__(
        self,
        cfg: Any,
        saved_map: Any,
        out_dir: str | Path,
        settings: Any = None,
        mesh: Any = None,
        points: Any = None,
        modified: bool = False,
        text: Any = None,
    ) -> None:
        from ffframework.ui.map_session import MapSession

        web = cfg.get("web") if hasattr(cfg, "get") else None
        out = Path(out_dir)
        text_settings = text
        self.session = MapSession(
            saved_map,
            settings,
            map_path=out / "map.pt",
            export_dir=out,
            overlay_width=int(_get(web, "overlay_width", 160)),
            seed=int(_get(cfg, "seed", 0)),
            mesh=mesh,
            points=points,
            chunk=int(_get(cfg, "chunk", 65536)),
            modified=modified,
            text=text_settings,
        )
        self.keep_open_s = float(_get(web, "keep_open_s", -1))
        try:
            self.ui = start_web_ui(self.session, web)
        except BaseException:
            self.session.close()
            raise

    def serve(self) -> None:
        """Serve for ``keep_open_s`` seconds (until Ctrl-C when negative), then stop."""
        try:
            keep_open(self.keep_open_s, "labelling the saved map; serving until Ctrl-C")
        finally:
            self.session.close()
            self.ui.stop()
            if self.session.unsaved:
                print(
                    "ffusion web UI: stopped; the last changes were not saved (use Save map)",
                    flush=True,
                )
