"""One browser's Hardware tab: the source, the device address, Connect, the link status and the fault log."""

from __future__ import annotations

import time

import viser

from exoffc_app.logic.session import Session
from exoffc_app.logic.source_switch import ADDRESS_LABEL, HARDWARE, SIMULATED, SOURCES, SourceSwitch
from exoffc_app.views.status_text import fault_log_markdown, link_markdown, source_markdown


class HardwarePanel:
    """One browser's Hardware tab (built inside that tab): source, address, Connect, link, fault log."""

    def __init__(self, client: viser.ClientHandle, session: Session, switch: SourceSwitch) -> None:
        self.client, self.session, self.switch, self.id = client, session, switch, client.client_id
        gui = client.gui
        config = switch.config()
        address = getattr(config, "hardware", None)
        self.source = gui.add_dropdown("Source", SOURCES, initial_value=HARDWARE if address else SIMULATED)
        self.address = gui.add_text(ADDRESS_LABEL, address or "127.0.0.1:9000")
        self.connect = gui.add_button("Connect", icon=viser.Icon.PLUG_CONNECTED)
        self.connect.on_click(lambda e: self._connect())
        self.outcome = gui.add_markdown("")
        self.link = gui.add_markdown("")
        self.log = gui.add_markdown("")
        self.note = ""
        """This browser's last refusal (a bad address, not the holder), shown until its next attempt."""
        self.dirty = False
        """Set by a callback: the frame thread refreshes the tab at its next frame."""
        self.refresh()

    def _connect(self) -> None:
        source, address = str(self.source.value), str(self.address.value)
        self.note = f"Connecting to udp://{address.strip()}… (starting the loop)" if source == HARDWARE else ""
        self.dirty = True
        outcome = self.switch.switch(self.id, source, address)
        failed = "could not connect" in outcome.message
        self.note = "" if outcome.ok or failed else f"❌ **Refused**: {outcome.message}"
        if outcome.ok:
            self.client.add_notification("Source", outcome.message, auto_close_seconds=4.0)
        else:
            self.client.add_notification("Connect failed" if failed else "Connect refused", outcome.message,
                                         auto_close_seconds=10.0, color="red")  # fmt: skip
        self.dirty = True  # the frame thread shows the outcome

    def refresh(self) -> None:
        """Roles, the source line, the link status and the fault log (1 Hz, and after Connect)."""
        self.dirty = False
        status = self.session.status
        holds = self.session.can_edit(self.id)
        for h in (self.source, self.address, self.connect):
            h.disabled = not holds
        source = source_markdown(status, self.switch) + (f"\n\n{self.note}" if self.note else "")
        for handle, text in ((self.outcome, source), (self.link, link_markdown(status)),
                             (self.log, fault_log_markdown(status, now=time.monotonic()))):  # fmt: skip
            if handle.content != text:
                handle.content = text
