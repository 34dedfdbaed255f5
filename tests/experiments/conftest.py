import sys
from pathlib import Path

# the task module must be importable by name in spawned workers
sys.path.insert(0, str(Path(__file__).parent))
