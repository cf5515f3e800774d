"""The dashboard's dialogs: a new delivery, and the confirmation that releases the e-stop."""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Label, OptionList
from textual.widgets.option_list import Option

#: The first choice of "from": the robot collects nothing, it carries what it has on board.
HERE = "(where it is)"


class DeliverScreen(ModalScreen[tuple[str | None, str] | None]):
    """Pick "from" and "to" among the stations (arrows, Enter); Escape cancels. Dismissed with
    (from or None, to)."""

    DEFAULT_CSS = """
    DeliverScreen { align: center middle; }
    DeliverScreen > Vertical { width: 64; height: 18; border: thick $accent; background: $surface; }
    DeliverScreen Horizontal { height: 1fr; }
    DeliverScreen OptionList { width: 1fr; height: 1fr; }
    DeliverScreen Label { width: 1fr; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "dismiss_none", "cancel")]

    def __init__(self, stations: list[tuple[str, str]]) -> None:
        """``stations``: (id, label) pairs."""
        super().__init__()
        self.stations = stations
        self.origin: str | None = None

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label("New delivery — pick FROM, Enter, then TO, Enter (Esc cancels)", id="prompt")
            with Horizontal():
                yield OptionList(
                    Option(HERE, id="__here__"),
                    *(Option(label, id=sid) for sid, label in self.stations),
                    id="from",
                )
                yield OptionList(
                    *(Option(label, id=sid) for sid, label in self.stations), id="to", disabled=True
                )

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        chosen = event.option.id
        if event.option_list.id == "from":
            self.origin = None if chosen == "__here__" else chosen
            destination = self.query_one("#to", OptionList)
            destination.disabled = False
            destination.highlighted = 0
            destination.focus()
            self.query_one("#prompt", Label).update(f"from {self.origin or HERE}: now pick TO, Enter")
        elif chosen is not None:
            self.dismiss((self.origin, chosen))

    def action_dismiss_none(self) -> None:
        self.dismiss(None)


class ConfirmScreen(ModalScreen[bool]):
    """A yes-or-no question: y confirms, n or Escape does not."""

    DEFAULT_CSS = """
    ConfirmScreen { align: center middle; }
    ConfirmScreen > Label { width: 60; border: thick $error; background: $surface; padding: 1 2; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("y", "answer(True)", "yes"),
        Binding("n", "answer(False)", "no"),
        Binding("escape", "answer(False)", "no"),
    ]

    def __init__(self, question: str) -> None:
        super().__init__()
        self.question = question

    def compose(self) -> ComposeResult:
        yield Label(f"{self.question}\n\n[b]y[/b] yes    [b]n[/b] no")

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)
