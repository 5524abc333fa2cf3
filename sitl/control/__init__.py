"""The inner loops the paper assumes: velocity/altitude PID -> Eq. (3)-(4) -> attitude/rate PID."""
