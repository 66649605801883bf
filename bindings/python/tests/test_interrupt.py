"""Ctrl-C during a long call: the factorizer checks Python's signals between its work units (frame
encodings, DDIM steps), so KeyboardInterrupt arrives within a step, not when the call returns, and
the factorizer works afterwards."""

import os
import signal
import threading
import time

import numpy as np

# Repeats of the bundled 4-frame clip: 16 frames, about 40 s uninterrupted on lavapipe (4 frames take
# about 9 s), against the 5 s the interrupt is given.
REPEATS = 4


def test_sigint_stops_a_long_factorize_clip(clip, factorizer):
    frames, masks = clip
    expected = factorizer.factorize(frames, masks, target=2).env
    long_frames, long_masks = np.tile(frames, (REPEATS, 1, 1, 1)), np.tile(masks, (REPEATS, 1, 1))
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    sent = []

    def interrupt():
        sent.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGINT)

    timer = threading.Timer(1.0, interrupt)
    interrupted = None
    try:
        timer.start()
        try:
            factorizer.factorize_clip(long_frames, long_masks)
        except KeyboardInterrupt:
            interrupted = time.perf_counter()
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    assert interrupted is not None and sent, "the call ran to its end without a KeyboardInterrupt"
    # The whole run takes far longer than this (see REPEATS); a step takes well under a second.
    delay = interrupted - sent[0]
    assert delay < 5.0, f"KeyboardInterrupt came {delay:.1f} s after SIGINT: at the end of the call, not between steps"
    again = factorizer.factorize(frames, masks, target=2).env
    assert (again == expected).all(), "the factorizer gives another result after an interrupted call"
