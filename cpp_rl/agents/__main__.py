import sys

from cpp_rl.agents import main

sys.exit(main())
