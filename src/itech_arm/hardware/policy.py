"""Who may write what through mdport: the write policy.

By default mdport refuses, before anything reaches the line:

* every **broadcast** (device 0): one frame would act on every drive at once and nobody answers it, so nothing
  confirms what happened;
* every write that touches a **guarded register** of a drive (:data:`~itech_arm.hardware.registers.GUARDED`:
  the limits, the watchdog, the scalings and home offset, the flash commands): whoever lowers the watchdog or
  raises a limit defeats every check built on it;
* every write to the emulator's **control device** (it injects faults).

Maintenance mode (commissioning, ``itech-arm mdport --maintenance``) lifts all three and says so in the
statistics. Reads are always allowed.

>>> from itech_arm.hardware.protocol import Transaction
>>> refusal(Transaction(6, 2, write_address=0x15, values=(0,)), maintenance=False)
'watchdog_timeout is a guarded register (limits, watchdog, scalings, flash): written only in maintenance mode'
>>> refusal(Transaction(6, 2, write_address=0x15, values=(0,)), maintenance=True) is None
True
>>> refusal(Transaction(23, 2, 0x50, 6, 0x40, (15, 0, 0, 0, 0, 0)), maintenance=False) is None
True
"""

from __future__ import annotations

from itech_arm.hardware.protocol import READ_FCS, Transaction
from itech_arm.hardware.registers import guarded_in

EMULATOR_CONTROL_ID = 247  # the driver emulator's control device (itech_arm.hardware.emulator.CONTROL_ID)


def refusal(t: Transaction, *, maintenance: bool, control_id: int = EMULATOR_CONTROL_ID) -> str | None:
    """Why the policy refuses transaction ``t`` (None: allowed)."""
    if maintenance or t.fc in READ_FCS:
        return None
    if t.device == 0:
        return "broadcasts act on every drive unconfirmed: sent only in maintenance mode"
    if control_id and t.device == control_id:
        return f"device {control_id} is the emulator's fault-injection device: written only in maintenance mode"
    guarded = guarded_in(t.write_address, len(t.values))
    if guarded:
        what = ", ".join(guarded)
        verb = "is a guarded register" if len(guarded) == 1 else "are guarded registers"
        return f"{what} {verb} (limits, watchdog, scalings, flash): written only in maintenance mode"
    return None
