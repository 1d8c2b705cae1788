name: elsewhere
part: support/no_such_part.yaml
