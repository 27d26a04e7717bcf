"""One module per robot; importing this package registers every task."""
# Each module below calls `envs_mjx.registry.register(...)` at import.
from envs_mjx.tasks import hopper  # noqa: F401
from envs_mjx.tasks import ant  # noqa: F401
from envs_mjx.tasks import humanoid  # noqa: F401
from envs_mjx.tasks import halfcheetah  # noqa: F401
from envs_mjx.tasks import walker2d  # noqa: F401
from envs_mjx.tasks import swimmer  # noqa: F401
from envs_mjx.tasks import circle  # noqa: F401
