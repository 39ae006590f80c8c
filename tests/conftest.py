"""The test session is a long run like a CLI command: it stores its compiled programs in the
persistent cache (``jaxmorph.configure``; ``JAXMORPH_CACHE_DIR`` moves it, ``off`` disables it),
so that the subprocesses the tests start (CLI runs, sweep workers, the README's example) load
them instead of compiling each again. ``import jaxmorph`` alone does not do this."""

import jaxmorph

jaxmorph.configure(cache=True, malloc=False)
