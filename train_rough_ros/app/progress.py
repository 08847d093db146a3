"""A small progress bar on stderr (redrawn in place on a terminal, every 10 % otherwise)."""
import sys
import time


class Progress:
    """Call with the fraction done (0..1); ``close()`` ends the line."""

    def __init__(self, label: str, stream=None, enabled: bool = True):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.start = time.monotonic()
        self._last_decile = -1
        self._tty = hasattr(self.stream, 'isatty') and self.stream.isatty()
        self._done = False

    def __call__(self, fraction: float) -> None:
        """Show ``fraction`` done."""
        if not self.enabled or self._done:
            return
        fraction = min(max(fraction, 0.0), 1.0)
        elapsed = time.monotonic() - self.start
        if self._tty:
            bar = '#' * int(30 * fraction)
            self.stream.write(f'\r{self.label} [{bar:<30}] {100 * fraction:5.1f} % '
                              f'{elapsed:6.1f} s')
            self.stream.flush()
        elif int(10 * fraction) > self._last_decile:
            self._last_decile = int(10 * fraction)
            self.stream.write(f'{self.label}: {int(100 * fraction):3d} % ({elapsed:.1f} s)\n')
            self.stream.flush()
        if fraction >= 1.0:
            self.close()

    def close(self) -> None:
        """Finish the line."""
        if self.enabled and self._tty and not self._done:
            self.stream.write('\n')
            self.stream.flush()
        self._done = True
