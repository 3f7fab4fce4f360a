"""The domain contract: seven promises every registered domain keeps (``test_contract.py``).

``catalogue.py`` lists the domains (everything ``stratagem.domains.registered()``
knows, plus capture the flag at two team sizes, the Python twin of a tabular
problem and the MPE example), ``checks.py`` holds one function per promise, and
``test_contract_can_fail.py`` shows that each planted breakage fails exactly the
promise it breaks. Registering a domain is all it takes to put it through.
"""
