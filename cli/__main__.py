"""``python -m bakekit_cli``: the same as the ``bakekit`` console script."""
from .main import main

if __name__ == "__main__":
    main()
