"""The rules that judge a job and a built model, one line per problem naming the file, the
key, the value and what was expected: between the keys of a job file (`job`, applied when
it is loaded) and of a built model or the global figures of a distributed set-up (`model`,
applied by the set-ups and `pdem validate`). A mesh's geometry is checked and repaired where
it is read (`pdem.specimen.check`), since a repair rewrites it.
"""
