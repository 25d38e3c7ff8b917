"""``python -m cfstream``: the same as the ``cfstream`` command."""

import sys

from cfstream.streamer.cli.main import main

sys.exit(main())
