"""Unit tests of the ``.dpomdp`` reader's parts (lexer, reader, tables): issue 15."""
