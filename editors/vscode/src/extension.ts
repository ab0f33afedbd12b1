// Starts `pspc lsp` for .psp files; everything the editor shows comes from the server.
import * as vscode from "vscode";
import { LanguageClient, LanguageClientOptions, ServerOptions, TransportKind } from "vscode-languageclient/node";

let client: LanguageClient | undefined;

export async function activate(context: vscode.ExtensionContext): Promise<void> {
  const command = vscode.workspace.getConfiguration("pspc").get<string[]>("serverCommand", ["pspc", "lsp"]);
  const serverOptions: ServerOptions = {
    command: command[0],
    args: command.slice(1),
    transport: TransportKind.stdio,
  };
  const clientOptions: LanguageClientOptions = {
    documentSelector: [{ scheme: "file", language: "psp" }, { scheme: "untitled", language: "psp" }],
    synchronize: { fileEvents: vscode.workspace.createFileSystemWatcher("**/*.params.json") },
  };
  client = new LanguageClient("pspc", "pspc language server", serverOptions, clientOptions);
  context.subscriptions.push({ dispose: () => void client?.stop() });
  await client.start();
}

export async function deactivate(): Promise<void> {
  await client?.stop();
}
