"""stratagem: adversarial policy switching for decentralised asynchronous teams."""

__version__ = "0.1.0"
