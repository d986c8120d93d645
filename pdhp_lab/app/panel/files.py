"""The Files tab: export and upload of weights and scenarios, the offline snapshot, and the
upload size limit (refused when announced, before its parts are buffered)."""
from __future__ import annotations

import threading

from ..files import MAX_UPLOAD_BYTES, display_name
from .base import REFUSALS, could_not_load

__all__ = ["FilesPanel"]


class FilesPanel:
    def _build_files_tab(self) -> None:
        gui = self.gui
        self.gui_export = gui.add_button("Export weights", disabled=True,
                                         hint="Download the trained weights as JSON (scenario included)")
        self.gui_upload = gui.add_upload_button("Upload weights or scenario", mime_type="*/*",
                                                hint="A weights .json (replayed and evaluated on the current "
                                                     "scenario) or a scenario .yaml")
        self.gui_save = gui.add_button("Save scenario", hint="Download the scenario as YAML "
                                                             "(accepted by `pdhp-lab train`)")
        self.gui_snapshot = gui.add_button("Export snapshot",
                                           hint="Download a self-contained HTML replay of the scene")
        self.gui_export.on_click(self._on_export)
        self.gui_upload.on_upload(self._on_upload)
        self._limit_uploads()
        self.gui_save.on_click(self._on_save)
        self.gui_snapshot.on_click(self._on_snapshot)
        self.gui_files_msg = gui.add_markdown("")

    def _refresh_files(self, snap) -> None:
        self._set(self.gui_upload, "disabled", snap["busy"])

    def _limit_uploads(self) -> None:
        """Refuse an upload larger than MAX_UPLOAD_BYTES when it is announced,
        before its parts are buffered (viser itself would keep any size in
        memory). Runs after viser's own handler of the announcement."""
        from viser import _messages

        def on_start(client_id, msg) -> None:
            if msg.source_component_uuid != self.gui_upload._impl.uuid or msg.size_bytes <= MAX_UPLOAD_BYTES:
                return
            self.gui._current_file_upload_states.pop(msg.transfer_uuid, None)   # later parts are dropped
            # a final acknowledgement ends the page's "uploading" state (the button stays usable)
            self.gui._websock_interface.queue_message(_messages.FileTransferPartAck(
                source_component_uuid=msg.source_component_uuid, transfer_uuid=msg.transfer_uuid,
                transferred_bytes=msg.size_bytes, total_bytes=msg.size_bytes))
            name = display_name(msg.filename)
            text = (f"{name}: {msg.size_bytes / 1e6:.1f} MB is too large (uploads are limited to "
                    f"{MAX_UPLOAD_BYTES / 1e6:.0f} MB); refused without reading it.")
            self.lab.show_message(text, "warning")
            self._set(self.gui_files_msg, "content", could_not_load(name, text))
            client = self.lab.server.get_clients().get(client_id)
            if client is not None:
                # turn the page's own upload notification ("upload-<transfer>", which the
                # acknowledgement just marked successful) into the refusal, once it is shown
                note = _messages.NotificationUpdateMessage("upload-" + msg.transfer_uuid, _messages.NotificationProps(
                    title="Upload refused", body=text, loading=False, with_close_button=True,
                    auto_close_seconds=10.0, color="yellow"))

                def send(note=note):
                    import warnings
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")       # the tab may be gone by now
                        client._websock_connection.queue_message(note)
                t = threading.Timer(0.4, send)
                t.daemon = True
                t.start()

        self.lab.server._websock_server.register_handler(_messages.FileTransferStartUpload, on_start)

    # ------------------------------------------------------------ callbacks
    def _on_export(self, ev) -> None:
        self._commit_typed(ev)
        try:
            name, text = self.lab.export_weights()
        except REFUSALS as exc:
            self.refuse(ev.client, str(exc))
            return
        if self._download(ev, name, text.encode("utf-8")):
            self._set(self.gui_files_msg, "content", f"Downloaded `{name}`.")

    def _on_save(self, ev) -> None:
        self._commit_typed(ev)
        name, text = self.lab.scenario_yaml()
        if self._download(ev, name, text.encode("utf-8")):
            self._set(self.gui_files_msg, "content", f"Downloaded `{name}`.")

    def _on_snapshot(self, ev) -> None:
        self._commit_typed(ev)
        try:
            html = self.lab.snapshot_html()
        except Exception as exc:  # must not kill the server
            self.refuse(ev.client, f"snapshot failed: {type(exc).__name__}: {exc}")
            return
        name = display_name(f"snapshot-{self.lab.scenario.name}.html")
        if self._download(ev, name, html.encode("utf-8")):
            self._set(self.gui_files_msg, "content", f"Downloaded `{name}` ({len(html) // 1024} KiB, opens offline).")

    def _on_upload(self, ev) -> None:
        self._commit_typed(ev)
        f = self.gui_upload.value
        name = display_name(f.name)
        try:
            msg = self.lab.load_file(name, f.content)
        except REFUSALS as exc:
            self.refuse(ev.client, str(exc))
            self._set(self.gui_files_msg, "content", could_not_load(name, str(exc)))
            return
        except Exception as exc:  # an unexpected failure must not kill the server
            text = f"{name}: {type(exc).__name__}: {exc}"
            self.refuse(ev.client, text)
            self._set(self.gui_files_msg, "content", could_not_load(name, text))
            return
        self._set(self.gui_files_msg, "content", msg)
