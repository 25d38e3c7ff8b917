# cfstream opcua --config examples/opcua/opcua.yaml: the OPC UA gateway's settings (docs/opcua.md;
# every key: docs/reference/opcua.md). File names are relative to this file's folder; an
# installed gateway keeps them in /etc/cfstream/opcua/, owned by its user.
endpoint: opc.tcp://127.0.0.1:4840/cfstream   # loopback: only this machine may connect
security:
  policies: [Basic256Sha256_SignAndEncrypt, Basic256Sha256_Sign]   # no unencrypted channel
  certificate: server-cert.pem
  private_key: server-key.pem       # chmod 600: the gateway refuses a key others may read
  users_file: opcua-users.yaml      # chmod 600 too; hashes by cfstream opcua --hash-password
  anonymous: false                  # true: anonymous sessions may read (never call, write)
