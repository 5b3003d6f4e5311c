"""The aside context of a `LlamaModel`: short prompts outside the agent's conversation (the
meaning step's plain question), scored in a context of their own so that the conversation's KV
state stays where it is. The aside shares the model's weights (`contexts.side_llama`)."""
from __future__ import annotations

import contextlib
import threading

ASIDE_CTX = 1024  # the context of `aside()`: its longest prompt is the question about a shortlist (~400 tokens)


class AsideContext:
    """`aside`, `aside_soon` and their cleanup for `LlamaModel` (which provides `_new_aside`)."""

    def aside(self):
        """A second context on the same weights for a short prompt outside the agent's
        conversation, so that scoring it does not evict the conversation's KV state. Made on
        first use, or by `aside_soon`'s thread (then this waits for it); small (ASIDE_CTX), no
        disk cache."""
        side = self.__dict__.get("_aside")
        if side is None:
            side = self._aside = self._pending_aside() or self._new_aside(ASIDE_CTX)
        return side

    def aside_soon(self) -> None:
        """Start making the aside context in a background thread (llama.cpp allocates outside the
        GIL), so that it is ready when the meaning step asks its question. What is made is the
        same as on first use. A no-op once made or being made."""
        if self.__dict__.get("_aside") is not None or self.__dict__.get("_aside_thread") is not None:
            return
        box: dict = {}

        def make() -> None:
            try:
                box["side"] = self._new_aside(ASIDE_CTX)
            except BaseException as exc:  # handed to aside(), which raises it where it is needed
                box["error"] = exc

        thread = threading.Thread(target=make, name="llmnav-aside-load", daemon=True)
        self._aside_thread = (thread, box)
        thread.start()

    def _pending_aside(self):
        """The context `aside_soon` is making, once made (its error raised here); None: none started."""
        pending = self.__dict__.pop("_aside_thread", None)
        if pending is None:
            return None
        thread, box = pending
        thread.join()
        if "error" in box:
            raise box["error"]
        return box["side"]

    def close_aside(self) -> None:
        side = self.__dict__.pop("_aside", None)
        with contextlib.suppress(Exception):  # one still being made: wait for it, then free it too
            side = side or self._pending_aside()
        if side is not None:
            side.close()
